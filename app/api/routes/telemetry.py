"""``GET /api/sessions/{id}/telemetry``: a session's full-rate telemetry, by time range and
decimation, as CSV (units in the column names) or JSON, streamed piece by piece."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query, status
from fastapi.responses import StreamingResponse

from app.api.deps import CurrentUser, ServicesDep
from app.schemas.common import PathId, errors
from app.telemetry_query import csv_stream, iter_telemetry, json_stream

router = APIRouter(prefix="/api/sessions", tags=["telemetry"])


@router.get(
    "/{session_id}/telemetry",
    responses={
        200: {
            "description": "CSV (`text/csv`) or JSON (`{session_id, columns, rows}`)",
            "content": {"text/csv": {}, "application/json": {}},
        },
        **errors(401, 404),
    },
)
def session_telemetry(
    session_id: PathId,
    services: ServicesDep,
    _user: CurrentUser,
    format: Literal["json", "csv"] = "json",
    from_s: Annotated[
        float | None,
        Query(alias="from", allow_inf_nan=False, description="session time [s], inclusive"),
    ] = None,
    to_s: Annotated[
        float | None,
        Query(alias="to", allow_inf_nan=False, description="session time [s], exclusive"),
    ] = None,
    every: Annotated[int, Query(ge=1, le=1_000_000, description="every N-th sample")] = 1,
) -> StreamingResponse:
    if from_s is not None and to_s is not None and to_s < from_s:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            [{"loc": ["query", "to"], "msg": "to is before from", "type": "value_error"}],
        )
    try:
        pieces = iter_telemetry(services.session_factory, session_id, from_s, to_s, every)
    except LookupError:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"session {session_id} not found") from None
    if format == "csv":
        name = f"session-{session_id}-telemetry.csv"
        return StreamingResponse(
            csv_stream(pieces),
            media_type="text/csv",
            headers={"Content-Disposition": f'attachment; filename="{name}"'},
        )
    return StreamingResponse(json_stream(pieces, session_id), media_type="application/json")
