# binpose: a CPU image that serves a checkpoint over HTTP (POST /predict, port 8000).
#
#   docker build -t binpose .
#   docker run --rm -p 8000:8000 -v "$PWD/runs/exp1/gs6d-ere/best.pt:/models/model.pt:ro" binpose
#   curl -F positions=@scan_000_positions.exr -F intensity=@scan_000_intensitymap.png \
#        http://127.0.0.1:8000/predict
#
# The checkpoint is mounted at /models/model.pt (BINPOSE_CHECKPOINT); the pretrained model
# shipped inside the package serves with -e BINPOSE_CHECKPOINT=pretrained. Every other setting is
# a BINPOSE_* variable (docker run -e BINPOSE_REFINE=icp -e BINPOSE_MAX_QUEUE=32 ...).
#
# torch: pyproject.toml pins torch==2.14.1, which PyPI serves as a CUDA build (several GB
# of nvidia-* wheels). The install below adds the PyTorch CPU index, where the same pinned
# version exists as 2.14.1+cpu: pip prefers it (a local "+cpu" build satisfies the pin
# ==2.14.1 and sorts above the plain one), so the image stays CPU-only with the pins kept.
# For the CUDA build from PyPI instead: --build-arg TORCH_INDEX_URL=https://pypi.org/simple
ARG PYTHON_IMAGE=python:3.11-slim

# ---- build stage: a virtual environment with the pinned install ---------------------------
FROM ${PYTHON_IMAGE} AS build
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
RUN python -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH
WORKDIR /src
# 1) the core dependencies and the serve extra's, exactly as pinned in pyproject.toml (a
#    layer rebuilt only when the pins change); not the viz extra: --rerun needs rerun-sdk
COPY pyproject.toml README.md ./
RUN python -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; print('\n'.join(p['dependencies'] + p['optional-dependencies']['serve']))" > requirements.txt \
    && pip install --extra-index-url "${TORCH_INDEX_URL}" -r requirements.txt
# 2) binpose itself (no dependency is touched again)
COPY binpose ./binpose
COPY service ./service
COPY data_tools ./data_tools
COPY synthetic ./synthetic
RUN pip install --no-deps . && binpose --version

# ---- runtime stage -------------------------------------------------------------------------
FROM ${PYTHON_IMAGE}
# libusb-1.0-0: open3d links libusb-1.0.so.0; libgl1/libegl1: open3d's GL/EGL libraries
# (loaded even headless); libgomp1: OpenMP. Versions come with the pinned base image.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends libusb-1.0-0 libgl1 libegl1 libgomp1 \
    && rm -rf /var/lib/apt/lists/*
RUN groupadd --system --gid 10001 binpose \
    && useradd --system --uid 10001 --gid 10001 --create-home --home-dir /home/binpose binpose \
    && mkdir /models && chown 10001:10001 /models
COPY --from=build /opt/venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    BINPOSE_CHECKPOINT=/models/model.pt \
    BINPOSE_HOST=0.0.0.0 \
    BINPOSE_PORT=8000
USER 10001:10001
WORKDIR /home/binpose
EXPOSE 8000
# /healthz is 200 while the process serves (also while the model loads); 503 once loading
# the checkpoint has failed. Readiness (model loaded and warm) is GET /readyz.
HEALTHCHECK --interval=30s --timeout=10s --start-period=120s --retries=3 \
    CMD ["python", "-m", "service.healthcheck"]
CMD ["binpose", "serve"]
