"""``GET /bins``: the bin catalogue (the names ``POST /predict?bin=`` takes)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends

from binpose.bins.catalogue import BinCatalogue
from binpose.errors import BinposeError
from binpose.jsontypes import JsonDict
from service.errors import ServiceError
from service.schemas import BinList, ErrorResponse
from service.state import ServiceState, get_state

router = APIRouter(tags=["bins"])


@router.get(
    "/bins",
    response_model=BinList,
    summary="The bin catalogue",
    responses={503: {"model": ErrorResponse, "description": "an unreadable catalogue"}},
)
def bins(state: Annotated[ServiceState, Depends(get_state)]) -> JsonDict:
    """The dataset's six built-in bin classes and the catalogue's own bins (binpose bins)."""

    catalogue = BinCatalogue()
    try:
        listed = [b.to_dict() for b in catalogue.bins()]
    except BinposeError as exc:
        raise ServiceError(503, str(exc)) from None
    return {"folder": str(catalogue.folder), "default": state.settings.bin, "bins": listed}
