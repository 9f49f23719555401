"""planecal demo: the paper's PUMA 560 experiment in simulation, calibrated with NLS and ILM."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from planecal import __version__
from planecal.cli.common import check_dir_output
from planecal.core.limits import seed_option
from planecal.core.problem import std_display
from planecal.data.io import (
    load_model,
    save_model,
    write_json,
    write_text,
    write_touches,
)
from planecal.identification.identify import identify
from planecal.output.htmlreport import write_report
from planecal.output.report import result_dict, run_result_dict, summary_text
from planecal.studies.experiment import (
    PAPER,
    TABLE4,
    ilm_problem,
    largest_error,
    paper_setup,
    run_experiment,
)
from planecal.studies.handover import pipeline_run, touches_of, tracker_points
from planecal.studies.scalestudy import scale_length_study, scale_study_text


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()

    seed_option(args.seed)
    check_dir_output("--out", args.out)
    out = Path(args.out)
    nominal = load_model("puma560")
    setup = paper_setup(nominal)
    exp = run_experiment(setup, np.random.default_rng(args.seed))
    nls, ilm = exp.results["nls"], exp.results["ilm"]
    sim = exp.simulation
    P, N = nls.poses, len(nls.free)
    target = setup.plane_sigma * np.sqrt((P - N) / P)

    lines = [
        f"planecal {__version__} demo: PUMA 560, true robot = Table 1 + Table 3, "
        f"{sim.theta_read.shape[0]} touches ({int(sim.is_grid.sum())} grid + "
        f"{int((~sim.is_grid).sum())} random), sigma_plane {setup.plane_sigma} mm, "
        f"sigma_theta {setup.joint_sigma * 1e3:.2f} mrad, seed {args.seed}",
        f"calibration on {P} touches, test on {len(exp.test_index)}; fixed: a2 = "
        f"{nominal.value('a2'):.2f} mm (its true value)",
        "",
        f"{'':34}{'paper':>12}{'planecal NLS':>14}{'planecal ILM':>14}",
        f"{'RMS plane distance, calibration':34}{PAPER['rms_calibration_mm']:>12.4f}"
        f"{nls.rms_after:>14.4f}{ilm.rms_after:>14.4f}",
        f"{'RMS plane distance, test':34}{PAPER['rms_test_mm']:>12.4f}"
        f"{nls.rms_test:>14.4f}{ilm.rms_test:>14.4f}",
        f"{'expected: sigma*sqrt((P-N)/P)':34}{'':>12}{target:>14.4f}",
        f"{'condition number':34}{PAPER['condition_number']:>12.2f}"
        f"{nls.condition_number:>14.2f}{ilm.condition_number:>14.2f}",
        f"{'noise amplification index':34}{PAPER['noise_amplification_index']:>12.2e}"
        f"{nls.noise_amplification_index:>14.2e}{ilm.noise_amplification_index:>14.2e}",
        f"{'chi-square / expected':34}{'120.3/97':>12}"
        f"{f'{nls.chi2:.1f}/{nls.chi2_expected:.0f}':>14}"
        f"{f'{ilm.chi2:.1f}/{ilm.chi2_expected:.0f}':>14}",
    ]
    for label, cal in (("NLS", nls), ("ILM", ilm)):
        nm, z = largest_error(cal, setup.true)
        lines.append(f"{'largest error / its std, ' + label:34}{'':>12}{f'{z:.2f} ({nm})':>14}")
    lines += ["", "chi-square verdicts:", f"  NLS: {nls.chi2_verdict}",
              f"  ILM: {ilm.chi2_verdict}"]
    if ilm.error_directions:
        b, w = ilm.error_directions[0], ilm.error_directions[-1]
        lines.append(f"ILM error directions: best {100 * b.remaining:.2f}%, worst "
                     f"{100 * w.remaining:.2f}% of the prior std remain (paper: 0.77%, 69.63%)")
    # the paper's Table 3 start with a 2 mrad prior: the standard case of a false prior
    bad = identify(ilm_problem(exp, nominal), method="ilm")
    lines.append(f"ILM started at the nominal model with a 2 mm/2 mrad prior (false: gamma6 is "
                 f"off by 14 deg): {bad.chi2_verdict}")

    study = scale_length_study(setup, np.random.default_rng(args.seed + 1))
    lines += ["", "open-loop calibration and the scale length (paper section 5.1, Table 2):",
              scale_study_text(study)]
    lines += ["", "standard deviations of the parameter errors (seed Table 4), mrad / mm:",
              f"{'param':>8}{'paper NLS':>11}{'paper ILM':>11}{'NLS':>9}{'ILM':>9}"]
    for nm in nls.free:
        pn, pi = TABLE4.get(nm, (float("nan"), float("nan")))
        lines.append(f"{nm:>8}{pn:>11.4f}{pi:>11.4f}{std_display(nm, nls.std[nm]):>9.4f}"
                     f"{std_display(nm, ilm.std[nm]):>9.4f}")

    cal_t, test_t = touches_of(exp)
    # the report: the same NLS fit through the pipeline (guard, predicted tip std, 3-D view),
    # scored against a simulated laser tracker (never used by the calibration)
    run = pipeline_run(exp)
    tracker = tracker_points(exp, np.random.default_rng(args.seed + 2))
    write_touches(out / "touches.csv", cal_t, comments=("planecal demo: calibration touches",))
    write_touches(out / "test.csv", test_t, comments=("planecal demo: test touches",))
    write_touches(out / "tracker.csv", tracker,
                  comments=("planecal demo: simulated laser tracker (true robot, marker = "
                            "true tip, tracker frame random, 0.02 mm per axis)",))
    save_model(out / "true.yaml", setup.true, header="true robot: Table 1 + Table 3")
    save_model(out / "calibrated.yaml", nls.model, header="NLS calibration of the demo")
    save_model(out / "calibrated_ilm.yaml", ilm.model, header="ILM calibration of the demo")
    extra = {"version": __version__, "command": "planecal " + " ".join(args._argv)}
    result = run_result_dict(run, extra, points=tracker, points_paths=[str(out / "tracker.csv")])
    write_json(out / "RESULT.json", result)
    write_json(out / "RESULT_ilm.json", result_dict(ilm, extra, test_theta=test_t.theta))
    report = write_report(result, out)
    acc = result["accuracy"]
    lines += ["", f"report: {report} (measured accuracy at {acc['count']} simulated tracker "
              f"points: 3-D RMS nominal {acc['nominal']['rms_mm']:.3f} mm, calibrated "
              f"{acc['calibrated']['rms_mm']:.3f} mm)"]
    write_text(out / "summary.txt", "\n".join(lines) + "\n\n" + summary_text(nls) + "\n\n"
               + summary_text(ilm) + "\n")
    if args.quiet:
        return 0
    print("\n".join(lines))
    print(f"\nwrote {out}/: touches.csv test.csv true.yaml calibrated.yaml calibrated_ilm.yaml "
          f"tracker.csv RESULT.json RESULT_ilm.json report.html (and its PNGs) summary.txt "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0

