"""The pages: the game at ``/``, the admin page at ``/admin``, the robot demo at ``/demo``."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, HTTPException, status
from fastapi.responses import FileResponse

FRONTEND_DIR = Path(__file__).resolve().parents[3] / "frontend"
PAGES = {"/": "index.html", "/admin": "admin.html", "/demo": "demo.html"}
PAGE_MISSING = "the page {name} is missing from frontend/; reinstall or check out the frontend"

router = APIRouter(tags=["pages"], include_in_schema=False)


def _page(name: str) -> FileResponse:
    path = FRONTEND_DIR / name
    if not path.is_file():
        raise HTTPException(status.HTTP_404_NOT_FOUND, PAGE_MISSING.format(name=name))
    return FileResponse(path, media_type="text/html", headers={"Cache-Control": "no-cache"})


@router.get("/")
def game_page() -> FileResponse:
    """The annotation game."""
    return _page(PAGES["/"])


@router.get("/admin")
def admin_page() -> FileResponse:
    """The admin page (it asks for the admin token)."""
    return _page(PAGES["/admin"])


@router.get("/demo")
def demo_page() -> FileResponse:
    """The live robot demo page."""
    return _page(PAGES["/demo"])
