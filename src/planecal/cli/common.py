"""Option parsing shared by the subcommands: --fix, noise, prior lists."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import numpy.typing as npt

from planecal.core.limits import float_option
from planecal.core.model import Model, ModelError
from planecal.core.problem import from_display, is_length
from planecal.data.io import check_outputs
from planecal.errors import InputError
from planecal.output.htmlreport import report_files

MAX_FIX_VALUE = 1e7
"""--fix NAME=VALUE: |VALUE| at most this (mm or deg)."""


def check_dir_output(option: str, path: str | None) -> None:
    """A folder output must not be an existing file (refused, never replaced)."""

    if path is not None and Path(path).exists() and not Path(path).is_dir():
        raise InputError(f"{option} {path}: exists and is not a directory; give a folder")


PLANE_NOISE_MM = (1e-6, 100.0)
"""--plane-noise-mm: the range accepted (mm); below 1 nm the chi-square is meaningless."""
NOISE_MAX = 100.0
"""--joint-noise-mrad (mrad) and --point-noise-mm (mm): at most this."""


def check_calibrate_options(args) -> None:
    """Every option of ``planecal calibrate`` checked before anything is read or computed:
    numbers in their stated ranges, and no output (``--out``, ``--model-out``, ``--export``,
    the ``--report`` folder) writing an input (``--data``, ``--test``, ``--robot`` with the
    URDF it names, ``--start``)."""

    if args.plane_noise_mm is not None:
        float_option(args.plane_noise_mm, "--plane-noise-mm", *PLANE_NOISE_MM)
    if getattr(args, "probe_repeatability_mm", None) is not None:
        float_option(args.probe_repeatability_mm, "--probe-repeatability-mm", *PLANE_NOISE_MM)
    parse_floats(args.joint_noise_mrad, "--joint-noise-mrad", high=NOISE_MAX)
    parse_floats(args.point_noise_mm, "--point-noise-mm", high=NOISE_MAX)
    if getattr(args, "outlier_threshold", None) is not None:
        float_option(args.outlier_threshold, "--outlier-threshold", 1.0, 1000.0)
    for item in getattr(args, "separation", None) or []:
        val = item.partition("=")[2]
        try:
            v = float(val)
        except ValueError:
            continue  # the LABEL=MM syntax is checked where it is parsed
        if not (math.isfinite(v) and abs(v) <= MAX_FIX_VALUE):
            raise InputError(f"--separation {item[:60]}: MM must be a finite number with "
                             f"|MM| <= {MAX_FIX_VALUE:g}")
    paths = [p.strip() for item in args.data for p in str(item).split(",") if p.strip()]
    points = [p.strip() for item in getattr(args, "points", None) or []
              for p in str(item).split(",") if p.strip()]
    inputs = [*paths, args.test, args.robot, args.start, *points]
    check_outputs([("--out", args.out), ("--model-out", args.model_out),
                   ("--export", args.export),
                   ("--residuals-out", getattr(args, "residuals_out", None))], inputs)
    if args.report:
        check_dir_output("--report", args.report)
        check_outputs([("--report", args.report)], inputs, folder_names=report_files())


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
                    v = float(val)
                except ValueError:
                    raise InputError(f"--fix {part}: '{val}' is not a number (mm or deg)") from None
                if not (math.isfinite(v) and abs(v) <= MAX_FIX_VALUE):
                    raise InputError(f"--fix {part}: the value must be a finite number with "
                                     f"|value| <= {MAX_FIX_VALUE:g} (mm or deg)")
                values[nm] = from_display(nm, v)
            if nm not in names:
                names.append(nm)
    return tuple(names), (model.with_values(values) if values else model)


def parse_floats(text: str | None, option: str, count: int | None = None, *,
                 high: float = math.inf) -> npt.NDArray[np.float64] | None:
    """'0.1' or '0.1,0.2,...' -> array; ``count`` values or one value broadcast.

    Every value must be finite and in [0, ``high``]."""
    if text is None:
        return None
    try:
        vals = np.array([float(t) for t in text.split(",")])
    except ValueError:
        raise InputError(f"{option} {text[:60]}: expected a number or a comma-separated "
                         "list") from None
    if np.any(~np.isfinite(vals)) or np.any(vals < 0):
        raise InputError(f"{option} {text[:60]}: values must be finite and >= 0")
    if np.any(vals > high):
        raise InputError(f"{option} {text[:60]}: values must be in [0, {high:g}]")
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
        out[nm] = v if is_length(nm) or math.isinf(v) else v * 1e-3
    for nm, v in out.items():
        if not (v >= 1e-9 and (math.isinf(v) or v <= 1e6)):
            raise InputError(f"--prior-std: the std of {nm} must be in [1e-9, 1e6] (mm or "
                             "mrad; inf for no prior)")
    return pair, (out or None)
