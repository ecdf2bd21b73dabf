"""binpose's HTTP service: ``POST /predict`` answers a scan with the bin's pose.

Build the app with :func:`service.app.create_app` (settings from ``BINPOSE_*``
environment variables, see :class:`service.settings.Settings`), or start it with
``binpose serve --checkpoint PATH``. Importing this package is cheap: FastAPI, torch and
OpenCV load only when the app is built or the model is loaded.
"""
