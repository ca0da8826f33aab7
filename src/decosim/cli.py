"""The ``decosim`` command line."""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from pathlib import Path

__all__ = ["main"]


def _system(target: str):
    from decosim.examples import EXAMPLES, example
    from decosim.system import load_system

    if target in EXAMPLES:
        return example(target)
    path = Path(target)
    if path.suffix.lower() != ".toml" and not path.exists():
        from decosim.errors import ConfigError

        raise ConfigError(f"{target!r} is neither a built-in example ({', '.join(EXAMPLES)}) nor a file")
    return load_system(path)


def _metrics_table(metrics) -> str:
    """Cases side by side (columns), floors as rows, like Table 3-1 / Figs. 3-10 … 3-16."""
    import pandas as pd

    order = list(dict.fromkeys(metrics["case"]))

    def pivot(values: pd.Series) -> str:
        tab = metrics.assign(v=values).pivot(index="floor", columns="case", values="v")[order]
        tab.columns.name = None
        return tab.to_string()

    rng = [
        f"{a or 0.0:.4g} .. {b or 0.0:.4g}" for a, b in zip(metrics["u_min"], metrics["u_max"], strict=True)
    ]
    frc = [f"{a / 1e3:.3g} .. {b / 1e3:.3g}" for a, b in zip(metrics["f_min"], metrics["f_max"], strict=True)]
    with pd.option_context("display.width", 250, "display.max_columns", 50, "display.precision", 3):
        parts = [
            "max |inter-storey drift| [cm]",
            pivot(metrics["max_abs_drift"] * 100),
            "\nmax |displacement relative to the ground| [cm]",
            pivot(metrics["max_abs_x"] * 100),
            "\ndamper command u seen by the plant [N], min .. max",
            pivot(pd.Series(rng, index=metrics.index)),
            "\ndamper force [kN], min .. max",
            pivot(pd.Series(frc, index=metrics.index)),
        ]
        if "sliding_held" in metrics and metrics["sliding_held"].notna().any():
            parts += [
                "\nISM in its boundary layer (|sigma| <= beta) [% of steps]",
                pivot((metrics["sliding_held"] * 100).round(1)),
            ]
    return "\n".join(parts)


def cmd_run(args: argparse.Namespace) -> int:
    from decosim.experiment import run_system

    system = _system(args.system)
    if args.engine:
        import dataclasses

        system = dataclasses.replace(system, engine=args.engine)
    if args.design:
        import dataclasses

        comps = tuple(
            dataclasses.replace(
                c,
                options={
                    **{k: v for k, v in c.options.items() if k not in ("gains", "gains_from")},
                    "design": args.design,
                },
            )
            if c.type == "ismc"
            else c
            for c in system.components
        )
        system = dataclasses.replace(system, components=comps)
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else Path("runs") / f"{system.name}-{stamp}"
    print(
        f"decosim: running {system.name} ({len(system.cases)} case(s), {system.n_steps} steps "
        f"of {system.step:g} s) -> {out}"
    )
    res = run_system(system, out, cases=args.case, figures=not args.no_figures, progress=not args.no_progress)
    if res.metrics is not None:
        print(
            "\nMaximum responses per floor, cases side by side (cf. thesis Table 3-1, Figs. 3-10 … 3-16):\n"
        )
        print(_metrics_table(res.metrics))
    print(
        f"\nwrote {out}/results.parquet, gains.json"
        + (", metrics.csv" if res.metrics is not None else "")
        + (f", {len(res.figures)} figures in figures/" if res.figures else "")
    )
    return 0


def cmd_examples(args: argparse.Namespace) -> int:
    from decosim.examples import EXAMPLES

    for name, (desc, _) in EXAMPLES.items():
        print(f"{name:20s} {desc}")
    return 0


def cmd_new(args: argparse.Namespace) -> int:
    from decosim.building import building_system, building_toml

    table = building_system(
        args.floors,
        record=args.record,
        stop=args.stop,
        step=args.step,
        controllers=not args.no_controllers,
        name=args.name or f"building-{args.floors}",
    )
    text = building_toml(table)
    if args.output in (None, "-"):
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text)
        print(f"wrote {args.output}")
    return 0


def cmd_fmus(args: argparse.Namespace) -> int:
    from decosim.fmus import available_models, build_all

    if args.action == "list":
        for m in available_models():
            print(m)
        return 0
    for path in build_all(rebuild=args.rebuild):
        print(path)
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from decosim.fmus import validate

    bad = 0
    for f in args.fmu:
        problems = validate(f)
        if problems:
            bad += 1
            print(f"{f}: {len(problems)} problem(s)")
            for p in problems:
                print(f"  - {p}")
        else:
            print(f"{f}: OK (FMI 2.0 Co-Simulation, no problems found)")
    return 1 if bad else 0


def cmd_design(args: argparse.Namespace) -> int:
    from decosim.design_cli import run_design

    return run_design(_system(args.system), args.algorithm, args.out, args)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for docs and tests)."""
    p = argparse.ArgumentParser(prog="decosim", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a built-in example or a system file")
    r.add_argument("system", help="example name (see `decosim examples`) or path to a .toml system file")
    r.add_argument("--out", help="output folder (default runs/<name>-<timestamp>)")
    r.add_argument("--case", action="append", help="run only this case (repeatable)")
    r.add_argument("--no-figures", action="store_true", help="do not write PNG figures")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument(
        "--design", metavar="ALG", help="design every ISMC controller's linear part with this algorithm"
    )
    r.add_argument(
        "--engine",
        choices=["auto", "native", "python"],
        help="master loop: compiled C where possible (auto, the default), or always Python",
    )
    r.set_defaults(func=cmd_run)
    e = sub.add_parser("examples", help="list the built-in examples")
    e.set_defaults(func=cmd_examples)
    n = sub.add_parser("new", help="write a system file")
    n.add_argument("kind", choices=["building"])
    n.add_argument("--floors", type=int, default=3)
    n.add_argument("--record", default="builtin:elcentro-peer-180")
    n.add_argument("--stop", type=float, default=53.7)
    n.add_argument("--step", type=float, default=1e-3)
    n.add_argument("--name")
    n.add_argument("--no-controllers", action="store_true")
    n.add_argument("-o", "--output", help="file to write (default: standard output)")
    n.set_defaults(func=cmd_new)
    f = sub.add_parser("fmus", help="build or list the plant FMUs")
    f.add_argument("action", choices=["build", "list"])
    f.add_argument("--rebuild", action="store_true")
    f.set_defaults(func=cmd_fmus)
    v = sub.add_parser("validate", help="check FMUs and print what is wrong")
    v.add_argument("fmu", nargs="+")
    v.set_defaults(func=cmd_validate)
    d = sub.add_parser("design", help="design decentralised gains for every subsystem")
    d.add_argument("system", help="example name or system file")
    d.add_argument("--algorithm", "-a", default="3-2", help="thesis algorithm number, e.g. 3-2, 3-4, 3-6")
    d.add_argument("--out", help="write the gains as JSON")
    d.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="tuning input of the algorithm (JSON value), e.g. --set lam=1.9; overrides the system file",
    )
    d.set_defaults(func=cmd_design)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``decosim`` console script."""
    from decosim.errors import DecosimError, SimulationError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SimulationError as exc:
        print(f"decosim: error: {exc}\n(partial results were kept on disk)", file=sys.stderr)
        return 3
    except DecosimError as exc:
        print(f"decosim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("decosim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
