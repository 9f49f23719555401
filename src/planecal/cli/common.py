"""Option parsing shared by the subcommands: --fix, noise, prior lists."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from planecal.core.model import Model, ModelError
from planecal.core.problem import from_display, is_length
from planecal.errors import InputError


def parse_fix(items: list[str] | None, model: Model) -> tuple[tuple[str, ...], Model]:
    """``--fix a2`` / ``--fix a2=432.3,d4`` (mm, deg) -> (names, model with the given values)."""
    names: list[str] = []
    values: dict[str, float] = {}
    for item in items or []:
        for part in filter(None, (p.strip() for p in item.split(","))):
            nm, _, val = part.partition("=")
            nm = nm.strip()
            try:
                status = model.status(nm)
            except ModelError as err:
                raise InputError(f"--fix {part}: {err}") from err
            if status == "defined":
                raise InputError(
                    f"--fix {part}: {nm} is structurally defined (zero by the frame "
                    "definitions), so it is never free; remove it from --fix"
                )
            if val:
                try:
                    values[nm] = from_display(nm, float(val))
                except ValueError:
                    raise InputError(f"--fix {part}: '{val}' is not a number (mm or deg)") from None
            if nm not in names:
                names.append(nm)
    return tuple(names), (model.with_values(values) if values else model)


def parse_floats(text: str | None, option: str,
                 count: int | None = None) -> npt.NDArray[np.float64] | None:
    """'0.1' or '0.1,0.2,...' -> array; ``count`` values or one value broadcast."""
    if text is None:
        return None
    try:
        vals = np.array([float(t) for t in text.split(",")])
    except ValueError:
        raise InputError(f"{option} {text}: expected a number or a comma-separated list") from None
    if np.any(~np.isfinite(vals)) or np.any(vals < 0):
        raise InputError(f"{option} {text}: values must be finite and >= 0")
    if count is not None and vals.size not in (1, count):
        raise InputError(f"{option} {text}: give one value or {count} (one per joint)")
    return vals if count is None or vals.size == count else np.full(count, vals[0])


def parse_separations(items: list[str] | None) -> dict[str, float]:
    """``--separation LABEL=MM`` (repeatable) -> {label: mm}; finite values only."""
    out: dict[str, float] = {}
    for item in items or []:
        lab, eq, val = item.partition("=")
        try:
            v = float(val)
        except ValueError:
            raise InputError(f"--separation {item}: expected LABEL=MM") from None
        if not eq or not lab.strip() or not math.isfinite(v):
            raise InputError(f"--separation {item}: expected LABEL=MM (a finite number)")
        out[lab.strip()] = v
    return out


def parse_prior(text: str | None) -> tuple[tuple[float, float] | None,
                                         dict[str, float] | None]:
    """``--prior-std LEN_MM,ANGLE_MRAD[,name=value...]`` -> ((mm, rad) for every free
    parameter by kind, or None; per-name overrides in mm / rad, or None).

    ``inf`` means no prior; ``--prior-std inf`` alone is ``inf,inf``. Per-parameter
    overrides use mm for lengths and mrad for angles.
    """
    if text is None:
        return None, None
    parts = [p.strip() for p in text.split(",") if p.strip()]
    plain = [p for p in parts if "=" not in p]
    over = [p for p in parts if "=" in p]
    if len(plain) == 1 and plain[0].lower() in ("inf", "infinity"):
        plain = [plain[0], plain[0]]
    if len(plain) not in (0, 2):
        raise InputError(f"--prior-std {text}: expected LEN_MM,ANGLE_MRAD then optional "
                         "name=value (or inf for no prior)")
    try:
        pair = (float(plain[0]), float(plain[1]) * 1e-3) if plain else None
    except ValueError:
        raise InputError(f"--prior-std {text}: LEN_MM and ANGLE_MRAD must be numbers") from None
    if pair is not None and not (pair[0] > 0 and pair[1] > 0):
        raise InputError(f"--prior-std {text}: the std must be > 0 (inf for no prior)")
    out: dict[str, float] = {}
    for p in over:
        nm, _, val = p.partition("=")
        nm = nm.strip()
        try:
            v = float(val)
        except ValueError:
            raise InputError(f"--prior-std {p}: '{val}' is not a number") from None
        if not v > 0:
            raise InputError(f"--prior-std: the std of {nm} must be > 0 (inf for no prior)")
        out[nm] = v if is_length(nm) or math.isinf(v) else v * 1e-3
    return pair, (out or None)
