"""How the rig simulator identifies itself, so a driver can tell it from a real device.

``neuro-mrac rig-sim`` answers Modbus's Read Device Identification (function 43/14) with
its vendor, product code, model and speed-up; a run at a speed-up (``--speedup N``)
drives only a device that says it is the simulator at that speed-up. A real device runs
at 1x: it names another vendor, or answers the request with an exception.
"""

from __future__ import annotations

import math

__all__ = ["PRODUCT", "VENDOR", "identity_fields", "speedup_of"]

VENDOR = "neuro_mrac"
PRODUCT = "rig-sim"


def identity_fields(model: str, speedup: float) -> dict[str, str]:
    """The simulator's identification: vendor, product, the model, its speed-up."""
    return {"VendorName": VENDOR, "ProductCode": PRODUCT, "ModelName": model,
            "UserApplicationName": f"speedup={speedup:g}"}


def speedup_of(vendor: str, product: str, application: str) -> float | None:
    """The speed-up a device identification states, or None when it is not the simulator."""
    if vendor != VENDOR or product != PRODUCT or not application.startswith("speedup="):
        return None
    try:
        value = float(application.partition("=")[2])
    except ValueError:
        return None
    return value if math.isfinite(value) and value > 0 else None
