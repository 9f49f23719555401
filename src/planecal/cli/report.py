"""planecal report: the HTML report of a RESULT.json (from calibrate --out)."""

from __future__ import annotations

import argparse
from pathlib import Path

from planecal.data.io import check_outputs
from planecal.errors import InputError
from planecal.output.htmlreport import load_result, report_files, write_report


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
