"""planecal report: the HTML report of a RESULT.json (from calibrate --out)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from planecal.core.limits import read_input_text
from planecal.data.io import check_outputs
from planecal.errors import InputError
from planecal.output.htmlreport import report_files, write_report

HELP = "write the self-contained HTML report (and PNGs) of a calibration RESULT.json"

_REQUIRED = ("method", "parameters", "free", "residuals_after_mm")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("result", metavar="RESULT.json", help="result of planecal calibrate --out")
    p.add_argument("--out", metavar="DIR",
                   help="directory for report.html and the PNGs (default: beside RESULT.json)")
    p.add_argument("--quiet", action="store_true")


def _int(text: str) -> int:
    if len(text.lstrip("-")) > 308:
        raise ValueError(f"the integer {text[:12]}... is too large")
    return int(text)


def load_result(path: str) -> dict:
    """Read and check a RESULT.json; errors are one ``InputError`` line."""
    text = read_input_text(path, "a RESULT.json")
    try:
        doc = json.loads(text, parse_int=_int)
    except json.JSONDecodeError as err:
        raise InputError(f"{path}:{err.lineno}: column {err.colno}: not valid JSON: "
                         f"{err.msg}") from err
    except ValueError as err:  # an integer beyond the float range
        raise InputError(f"{path}: not a RESULT.json: {err}; numbers must be within "
                         "+-1e308") from err
    except RecursionError as err:
        raise InputError(f"{path}: not a RESULT.json (nested too deeply)") from err
    if not isinstance(doc, dict):
        raise InputError(f"{path}: not a RESULT.json (expected a JSON object)")
    missing = [k for k in _REQUIRED if k not in doc]
    if missing:
        raise InputError(f"{path}: not a planecal calibrate result: key '{missing[0]}' is "
                         "missing (write one with planecal calibrate --out RESULT.json)")
    return doc


def run(args: argparse.Namespace) -> int:
    doc = load_result(args.result)
    out = Path(args.out) if args.out else Path(args.result).resolve().parent
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a directory")
    check_outputs([("--out", out)], [args.result], folder_names=report_files())
    try:
        path = write_report(doc, out)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError,
            OverflowError) as err:
        raise InputError(f"{args.result}: a key has the wrong shape or type for a "
                         f"report ({type(err).__name__}: {err})") from err
    if not args.quiet:
        print(f"wrote {path}")
    return 0
