"""web/: the browser side of the service.

* :class:`SessionViews`: the patient and therapist 3D views of one live session (viser),
  fed with :class:`control.state.LiveFrame` and :class:`control.state.IterationOverlay`
  (:class:`ViewClosed` once they have closed);
* :mod:`web.identity`: how a viser client is tied to the account the proxy authenticated;
* ``web/static/``: the dashboard and patient page (plain HTML/CSS/JS), see :func:`static_dir`.

Imports only viser, numpy and control's pure data modules; the server injects every action.
"""

from __future__ import annotations

from pathlib import Path

import viser

from web.identity import TICKET_HEADER, Admissions, Viewer
from web.panels import SessionInfo
from web.views import SessionViews, ViewCallbacks, ViewClosed

SUBPROTOCOL = f"viser-v{viser.__version__}"  # the WebSocket subprotocol viser's client offers


def static_dir() -> Path:
    """The folder of the dashboard's static files."""
    return Path(__file__).resolve().parent / "static"


def viser_client_index() -> Path:
    """viser's self-contained browser client (one ``index.html``) of the installed package."""
    path = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} is missing; reinstall viser==1.1.1 (the wheel ships the built client)"
        )
    return path


__all__ = [
    "SUBPROTOCOL",
    "TICKET_HEADER",
    "Admissions",
    "SessionInfo",
    "SessionViews",
    "ViewCallbacks",
    "ViewClosed",
    "Viewer",
    "static_dir",
    "viser_client_index",
]
