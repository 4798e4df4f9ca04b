"""``celld design station``: design a station that feeds a part library fastest.

::

    celld design station PART.toml [MORE_PARTS.toml ...] --station STATION.toml
               [--out DIR] [--belt-speeds V,...] [--lengths MM,...] [--pivots F,...]
               [--tilt-per-belt R,...] [--push-per-belt R,...] [--accels A,...]
               [--max-fence-speed DPS] [--max-belt-speed V] [--trials N]
               [--screen-trials N] [--screen-top K] [--seed S] [--min-success R]
               [--target PPM] [--no-twin] [--json]

Searches belt speed, tilt and push speeds (per unit of belt speed), fence length,
pivot position (fractions of the length from the left stop) and the fence drive's
acceleration over a grid (:mod:`planning.orienting.design`; defaults there), keeping
the station file's belt width, friction, stops and everything else. Each candidate is
judged as the daemon would run it: each part type's plan on that station, its motions,
the drop. The best candidates are screened in the MuJoCo twin (``--screen-trials`` per
part type, at most ``--screen-top`` candidates) and the first that passes is confirmed
with ``--trials`` per part type (:mod:`celld.design`). Writes into ``--out`` (default
``./design``): ``station.toml`` (the recommended station, loadable by ``celld run``,
``plan``, ``twin``), ``design.json`` (``celld.design/1``), ``design.txt`` and
``design.png`` (parts/min against belt speed, the binding limit marked). Prints the
text report, or with ``--json`` the document.

Exit codes: 0 a design was found and the twin confirmed it (at least ``--min-success``
per part type, default 0.95, and at least ``--target`` parts/min, default 6; with
``--no-twin``: a design was found); 1 bad input; 2 no design (no candidate feeds every
part type, or the twin failed every screened one: the report says which limit binds);
3 the twin's confirmation lies below ``--min-success`` or ``--target``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from pathlib import Path

__all__ = ["add_arguments", "run"]

EXIT_NO_DESIGN = 2
EXIT_BELOW_TARGET = 3


def _numbers(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas, got "
                                         f"{text!r}") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected finite numbers separated by commas, got "
                                         f"{text!r}")
    return values


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``celld design``'s arguments to its subparser."""
    sub = parser.add_subparsers(dest="what", metavar="WHAT")
    sub.required = True
    p = sub.add_parser("station", help="search belt, fence speeds, length and pivot for the "
                                       "largest parts/min of a library",
                       description=__doc__.splitlines()[0].replace("``", ""))
    p.add_argument("parts", nargs="+", metavar="PART.toml", help="the library's part files")
    p.add_argument("--station", required=True, metavar="STATION.toml",
                   help="the station to start from (curtain, planner, belt width, friction...)")
    p.add_argument("--out", default="design", metavar="DIR",
                   help="folder for station.toml, design.json, design.txt, design.png "
                        "(default ./design)")
    p.add_argument("--belt-speeds", type=_numbers, default=None, metavar="V,...",
                   help="belt speeds to try, mm/s")
    p.add_argument("--lengths", type=_numbers, default=None, metavar="MM,...",
                   help="fence lengths to try, mm")
    p.add_argument("--pivots", type=_numbers, default=None, metavar="F,...",
                   help="pivot positions, fractions of the length from the left stop "
                        "(0.5: the middle)")
    p.add_argument("--tilt-per-belt", type=_numbers, default=None, metavar="R,...",
                   help="tilt speeds per unit of belt speed, (deg/s)/(mm/s) (thesis 0.3)")
    p.add_argument("--push-per-belt", type=_numbers, default=None, metavar="R,...",
                   help="push speeds per unit of belt speed, (deg/s)/(mm/s) (thesis 1.5)")
    p.add_argument("--accels", type=_numbers, default=None, metavar="A,...",
                   help="fence drive accelerations to choose from, deg/s^2")
    p.add_argument("--max-fence-speed", type=float, default=None, metavar="DPS",
                   help="the fence drive's top speed, deg/s")
    p.add_argument("--max-belt-speed", type=float, default=None, metavar="V",
                   help="mark belt speeds above V mm/s infeasible (a limit you measured)")
    p.add_argument("--trials", type=int, default=20, metavar="N",
                   help="twin trials per part type confirming the design (default 20)")
    p.add_argument("--screen-trials", type=int, default=4, metavar="N",
                   help="twin trials per part type screening a candidate (default 4)")
    p.add_argument("--screen-top", type=int, default=6, metavar="K",
                   help="screen at most K candidates, best first (default 6)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the trials")
    p.add_argument("--min-success", type=float, default=0.95, metavar="R",
                   help="success rate each part type needs in the twin (default 0.95)")
    p.add_argument("--target", type=float, default=6.0, metavar="PPM",
                   help="parts/min the twin must confirm (default 6)")
    p.add_argument("--no-twin", action="store_true",
                   help="no twin trials: the analytic search only")
    p.add_argument("--json", action="store_true", help="print the celld.design/1 document")


def _fail(code: int, message: str) -> int:
    print(f"celld design: {message}", file=sys.stderr)
    return code


def run(args: argparse.Namespace) -> int:
    """Run ``celld design station``; returns the exit code."""
    from celld.config import ConfigError, load_part, load_station, repeated_part_name
    from celld.design import design_station, write_design
    from planning.orienting.design import DesignSpace

    for name in ("trials", "screen_trials", "screen_top"):
        if getattr(args, name) < 1:
            return _fail(1, f"--{name.replace('_', '-')}: expected at least 1, got "
                            f"{getattr(args, name)}")
    if not 0.0 <= args.min_success <= 1.0:
        return _fail(1, f"--min-success: expected a rate in [0, 1], got {args.min_success:g}")
    if not (math.isfinite(args.target) and args.target >= 0):
        return _fail(1, f"--target: expected parts/min >= 0, got {args.target:g}")
    try:
        sf = load_station(args.station, with_parts=False)
        files = [load_part(p) for p in args.parts]
    except ConfigError as exc:
        return _fail(1, str(exc))
    repeated = repeated_part_name(args.parts, files)
    if repeated is not None:
        return _fail(1, repeated)
    given = {"belt_speeds_mm_s": args.belt_speeds, "lengths_mm": args.lengths,
             "pivot_fractions": args.pivots, "tilt_per_belt": args.tilt_per_belt,
             "push_per_belt": args.push_per_belt, "fence_accels_dps2": args.accels,
             "max_fence_speed_dps": args.max_fence_speed,
             "twin_max_belt_speed_mm_s": args.max_belt_speed}
    flags = {"belt_speeds_mm_s": "--belt-speeds", "lengths_mm": "--lengths",
             "pivot_fractions": "--pivots", "tilt_per_belt": "--tilt-per-belt",
             "push_per_belt": "--push-per-belt", "fence_accels_dps2": "--accels",
             "max_fence_speed_dps": "--max-fence-speed",
             "twin_max_belt_speed_mm_s": "--max-belt-speed"}
    from celld.devices import twin_station_for

    # The belt's friction of the inertia limit: the station's twin (its [twin] table).
    given["belt_friction"] = twin_station_for(sf).belt_friction
    try:
        space = DesignSpace(**{k: v for k, v in given.items() if v is not None})
    except ValueError as exc:
        field = str(exc).split(":", 1)[0].removeprefix("DesignSpace.")
        return _fail(1, f"{flags.get(field, field)}: {str(exc).split(':', 1)[-1].strip()}")
    if not args.no_twin:
        try:  # is MuJoCo there?
            importlib.import_module("drivers.twin.world")
        except ImportError as exc:  # drivers.twin.errors.TwinUnavailable
            return _fail(1, f"{exc} (or run with --no-twin)")

    def say(msg: str) -> None:
        print(f"celld design: {msg}", file=sys.stderr)

    print(f"celld design: {space.size} candidate(s), {len(files)} part type(s)",
          file=sys.stderr)
    d = design_station(sf, files, space, twin=not args.no_twin,
                       screen_trials=args.screen_trials, screen_top=args.screen_top,
                       trials=args.trials, seed=args.seed, min_success=args.min_success,
                       progress=say)
    try:
        doc = write_design(d, sf, files, Path(args.out), target_parts_per_min=args.target)
    except OSError as exc:
        return _fail(1, f"{args.out}: cannot write: {exc.strerror}")
    if args.json:
        sys.stdout.write(json.dumps(doc, indent=2) + "\n")
    else:
        from celld.design import design_text

        sys.stdout.write(design_text(doc) + "\n")
    if d.chosen is None:
        return EXIT_NO_DESIGN
    conf = d.confirmation
    if conf is not None and (not conf.passed or conf.parts_per_min is None
                             or conf.parts_per_min < args.target):
        return EXIT_BELOW_TARGET
    return 0
