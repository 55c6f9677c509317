"""All API routes in one router."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.routes import (
    audit,
    auth,
    health,
    incidents,
    lifecycle,
    live,
    pages,
    patients,
    session_data,
    sessions,
    skills,
    users,
    viz,
)

api_router = APIRouter()
for module in (
    health,
    auth,
    users,
    patients,
    sessions,
    lifecycle,
    session_data,
    incidents,
    skills,
    audit,
    live,
):
    api_router.include_router(module.router)
for module in (viz, pages):  # browser views and pages (issue 6)
    api_router.include_router(module.router)
