"""The container's HEALTHCHECK: ``python -m service.healthcheck`` exits 0 when /healthz is 200.

Standard library only (no curl in the slim image, no torch import: it runs every 30 s).
The address comes from ``BINPOSE_PORT`` (default 8000) on 127.0.0.1, or ``--url``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import urllib.error
import urllib.request


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m service.healthcheck", description="exit 0 when GET /healthz is 200"
    )
    port = os.environ.get("BINPOSE_PORT", "8000")
    parser.add_argument(
        "--url",
        default=f"http://127.0.0.1:{port}/healthz",
        help="the health endpoint (default: http://127.0.0.1:$BINPOSE_PORT/healthz)",
    )
    parser.add_argument("--timeout", type=float, default=5.0, help="seconds (default: 5)")
    args = parser.parse_args(argv)
    try:
        with urllib.request.urlopen(args.url, timeout=args.timeout) as response:
            body = json.loads(response.read() or b"{}")
            print(f"healthy: {response.status} {body}")
            return 0
    except urllib.error.HTTPError as exc:
        print(f"unhealthy: {exc.code} {exc.read()[:300]!r}", file=sys.stderr)
    except (OSError, ValueError) as exc:
        print(f"unhealthy: {args.url}: {exc}", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
