"""``tjff-ocp study STUDY.yaml --out DIR [--cluster dask://HOST:PORT] [--resume] [--workers N]``.

Runs a parameter sweep or Monte-Carlo campaign (docs/studies.md) and writes ``DIR/results.parquet``,
``DIR/results.csv``, ``DIR/summary.json``, ``DIR/study.json`` and PNG plots. Exit code 0 if every
case succeeded, 1 if some did not (their rows say why), 2 for bad input.
"""
from __future__ import annotations

import argparse
import sys

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``study`` subcommand (no heavy imports here: they happen in :func:`run`)."""
    p = subparsers.add_parser(
        "study", help="parameter sweeps and Monte-Carlo campaigns from a study YAML (local pool or Dask)",
        description="Run every case of a study file (a base spec and what varies) on a local process pool, "
                    "or on a Dask cluster with --cluster, writing results.parquet, results.csv, summary.json "
                    "and plots to --out as the cases finish.")
    p.add_argument("spec", help="study YAML file, e.g. problems/studies/water_exit_design.yaml")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--cluster", metavar="dask://HOST:PORT", default=None,
                   help="run on an existing Dask distributed scheduler (overrides the study's cluster block)")
    p.add_argument("--resume", action="store_true", help="continue a study in --out: skip the cases already done")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local pool size (default: the machine's cores; 1 = in this process); with --cluster: "
                        "cases in flight")
    p.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a value of the base spec for every case, after the study's base.set "
                        "(e.g. --set transcription.intervals=12; repeatable)")
    p.add_argument("--no-continuation", action="store_true",
                   help="start every case from the cold guess (no warm start from solved neighbours)")
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument("--list", action="store_true", help="print the cases (id and values) and exit")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``study``: 0 if every case succeeded, 1 if some did not."""
    from tjff_ocp.errors import SpecError
    from tjff_ocp.study.runner import run_study
    from tjff_ocp.study.sampling import make_cases
    from tjff_ocp.study.spec import load_study

    if args.workers is not None and args.workers < 1:
        raise SpecError("<command line>", f"--workers must be >= 1 (got {args.workers})")
    study = load_study(args.spec, args.set)
    if args.list:
        cols = [p.column for p in study.parameters]
        print("case_id," + ",".join(cols))
        for c in make_cases(study):
            print(c.case_id + "," + ",".join(f"{c.values[k]:.6g}" for k in cols))
        return 0
    report = run_study(study, args.out, workers=args.workers, cluster=args.cluster, resume=args.resume,
                       continuation=False if args.no_continuation else None, stream=sys.stderr,
                       plots=not args.no_plots)
    s = report.summary
    return 0 if s["cases"] and s["succeeded"] == s["cases"] else 1
