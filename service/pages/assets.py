"""The Rerun web viewer's files as the installed ``rerun-notebook`` package ships them (the
same version as ``rerun-sdk``; installed without its notebook dependencies, see the Makefile):
its loader ``widget.js`` and the viewer's Wasm, which the loader fetches from beside itself."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

RERUN_PACKAGE = "rerun-notebook"
RERUN_VIEWER_FILES = {"widget.js": "text/javascript", "re_viewer_bg.wasm": "application/wasm"}


def rerun_viewer_file(name: str) -> Path | None:
    """The installed viewer file ``name`` (None when it is not one, or rerun-notebook is not installed)."""
    if name not in RERUN_VIEWER_FILES:
        return None
    try:
        dist = importlib.metadata.distribution(RERUN_PACKAGE)
    except importlib.metadata.PackageNotFoundError:
        return None
    path = Path(str(dist.locate_file(f"rerun_notebook/static/{name}")))
    return path if path.is_file() else None


def rerun_viewer_version() -> str | None:
    try:
        return importlib.metadata.version(RERUN_PACKAGE)
    except importlib.metadata.PackageNotFoundError:
        return None
