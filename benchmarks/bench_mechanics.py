"""Benchmark the push-align mechanics and the model build (not a test: prints a table).

Usage::

    .venv/bin/python benchmarks/bench_mechanics.py [--repeat N]

For thesis-like parts and random n-gons (n = 3..200; vertices on a circle, so that
nearly every edge is stable: the worst case for the model size; and star-shaped
nonconvex outlines), it times

* ``push_align``  - the exact mechanics of one part (classification, resting ranges,
  diameters), cache cleared before every run;
* ``build_model`` - the whole :class:`~planning.orienting.model.OrientingModel`
  (mechanics, readings, symmetry, every action range of every state), cache cleared;

and, for outlines up to 10,000 vertices, ``catch`` over 100,000 orientations. Times are
the median of ``--repeat`` runs, in milliseconds, on this machine. The output is a
markdown table for the README.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planning.mechanics import push as M
from planning.orienting.build import build_model
from planning.orienting.sensor import Curtain
from planning.part import Part, make_part

CURTAIN = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48, noise_mm=0.4)

THESIS_LIKE = {
    "rectangle 40x20 (Fig. 5.2)": [[0, 0], [40, 0], [40, 20], [0, 20]],
    "isosceles right triangle (Fig. 5.11)": [[0, 0], [30, 0], [0, 30]],
    "right triangle 50x30 (Fig. 4.14)": [[0, 0], [50, 0], [0, 30]],
    "regular 8-gon (Fig. 4.14)": (
        25 * np.c_[np.cos(np.arange(8) * np.pi / 4 + 0.2), np.sin(np.arange(8) * np.pi / 4 + 0.2)]
    ).tolist(),
    "L bracket (nonconvex)": [[0, 0], [60, 0], [60, 12], [14, 12], [14, 35], [0, 35]],
    "trapezoid": [[0, 0], [56, 0], [42, 22], [14, 22]],
}


def _clear() -> None:
    # push_align caches per part; a benchmark wants the cold cost every time.
    M._push_align_cached.cache_clear()


def _median_ms(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        _clear()
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def random_ngon(n: int, rng: np.random.Generator, *, star: bool) -> Part:
    """n random points on a circle (convex, nearly every edge stable: the largest
    model), or a random star-shaped (nonconvex) outline with radii in [0.6, 1] x 40 mm."""
    a = np.sort(rng.uniform(0.0, 2 * np.pi, n))
    r = 40.0 * (rng.uniform(0.6, 1.0, n) if star else np.ones(n))
    return make_part(f"{n}-gon", np.c_[r * np.cos(a), r * np.sin(a)])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    rng = np.random.default_rng(20261213)

    rows: list[tuple[str, int, int, int, float, float]] = []
    for name, v in THESIS_LIKE.items():
        part = make_part(name, v)
        pa = M.push_align(part)
        ranges = sum(len(r) for r in M.action_ranges(part))
        rows.append(
            (
                name,
                len(part.hull),
                pa.n_states,
                ranges,
                _median_ms(lambda part=part: M.push_align(part), args.repeat),
                _median_ms(lambda part=part: build_model(part, CURTAIN), args.repeat),
            )
        )
    for star, n in [(False, n) for n in (3, 5, 8, 12, 20, 50, 100, 200)] + [
        (True, n) for n in (12, 50, 200)
    ]:
        part = random_ngon(n, rng, star=star)
        pa = M.push_align(part)
        ranges = sum(len(r) for r in M.action_ranges(part))
        rows.append(
            (
                f"random {'star ' if star else ''}{n}-gon",
                len(part.hull),
                pa.n_states,
                ranges,
                _median_ms(lambda part=part: M.push_align(part), args.repeat),
                _median_ms(lambda part=part: build_model(part, CURTAIN), args.repeat),
            )
        )

    print(
        "| part | hull vertices | stable states | action ranges | push_align ms | build_model ms |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for name, h, n, r, t_pa, t_b in rows:
        print(f"| {name} | {h} | {n} | {r} | {t_pa:.3f} | {t_b:.3f} |")

    print()
    print(
        "| outline vertices | hull vertices | stable states | push_align ms |"
        " catch of 100,000 orientations ms |"
    )
    print("|---:|---:|---:|---:|---:|")
    theta = rng.uniform(0.0, 360.0, 100_000)
    for n in (100, 1_000, 10_000):
        a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
        v = np.c_[60 * np.cos(a), 25 * np.sin(a)]
        v[:, 1] = np.maximum(v[:, 1], -20.0)  # a flat base
        part = make_part(f"ellipse-{n}", v)
        t_pa = _median_ms(lambda part=part: M.push_align(part), args.repeat)
        pa = M.push_align(part)
        t_c = _median_ms(lambda part=part: M.catch(part, theta), args.repeat)
        print(f"| {n} | {len(part.hull)} | {pa.n_states} | {t_pa:.3f} | {t_c:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
