"""Cost of retunes at 1 kHz: design + realization + switch, and a stream of
64 channels retuned on every tick against the same stream without retunes.

Run:  .venv/bin/python benchmarks/bench_retune.py [--quick] [--json FILE]
(or ``python -m benchmarks retune``).

Cases (each retune goes through :class:`zshaper_ros.retune.Retuner` and
:meth:`zshaper_ros.stream.ShaperStream.retune`, as the shaper node's
``modes`` topic does; a stream of 6 channels):

* ``omega``: 2-hump EI, the mode gliding 4 -> 6 Hz, a new omega_n each time
  (goal: median <= 0.3 ms);
* ``zeta``: 2-hump EI at 5 Hz, the damping ratio stepping by 0.01 and back
  (every value new, goal: median <= 1 ms);
* ``three``: 2-hump EI for three damped modes (4, 11 and 23 Hz, zeta 0.02,
  0.05, 0.1), all of them moving a little each time (goal: every retune,
  the worst included, <= 5 ms);
* ``every tick``: 64 channels paced at 1 kHz in real time for 10 s (2 s
  with --quick), a retune on every tick (the mode gliding 4 -> 6 Hz and
  back, so every tick a new design, and its realization) against the same run
  without retunes: CPU time of this process (goal: ratio <= 1.5) and ticks
  served before the next one was due (the output rate kept).  Also the same
  run with the designs made before (only the stream's own cost of a
  retune on every tick).

The machine is shared and noisy: the ratios come from runs made one after
the other in the same process.  Linear algebra runs on one thread (the
package sets ``OPENBLAS_NUM_THREADS=1`` unless set: on a loaded 2-core
machine, threaded small solves were 5-10 times slower).
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import zshaper_ros  # noqa: F401  (first: its BLAS thread setting precedes numpy)
import numpy as np  # noqa: E402

from zshaper_ros.retune import Family, Retuner  # noqa: E402
from zshaper_ros.stream import ShaperStream, SparseTaps  # noqa: E402

RATE = 1000.0
W = 2.0 * math.pi
GOALS = {"omega": 0.3e-3, "zeta": 1.0e-3, "three": 5.0e-3, "cpu_ratio": 1.5}


def _retune_times(modes_seq, channels: int = 6) -> list[float]:
    """Seconds of each retune (design + realization + switch) along ``modes_seq``."""
    retuner = Retuner(Family("ei", 0.05, 2, 1, RATE))
    shaper, taps = retuner.retune(modes_seq[0])
    stream = ShaperStream(SparseTaps(taps))
    u = np.zeros(channels)
    stream.set_input(u)
    stream.tick()
    out = []
    for modes in modes_seq[1:]:
        t0 = time.perf_counter()
        _, taps = retuner.retune(modes)
        stream.retune(SparseTaps(taps))
        out.append(time.perf_counter() - t0)
        u += 1e-3
        stream.set_input(u)
        stream.tick()
    return out


def _summary(name: str, times: list[float], goal: float, worst: bool = False) -> dict:
    med = statistics.median(times)
    p99 = float(np.percentile(times, 99))
    judged = max(times) if worst else med
    return {"case": name, "retunes": len(times), "median_ms": 1e3 * med, "p99_ms": 1e3 * p99,
            "max_ms": 1e3 * max(times), "goal_ms": 1e3 * goal,
            "judged": "max" if worst else "median", "met": bool(judged <= goal)}


def retune_cases(quick: bool) -> list[dict]:
    n = 200 if quick else 1000
    omega = [[(f * W, 0.0)] for f in np.linspace(4.0, 6.0, n + 1)]
    up = np.round(np.arange(0.0, 0.3001, 0.01), 4)
    zs = np.concatenate([up, up[::-1][1:]])
    zeta = [[(5.0 * W * (1.0 + 1e-4 * i), float(z))] for i, z in enumerate(zs)]
    m = 30 if quick else 100
    three = []
    for i in range(m + 1):
        s = 1.0 + 0.2 * i / m
        three.append([(4 * W * s, 0.02 + 0.0001 * i), (11 * W * s, 0.05 + 0.0001 * i),
                      (23 * W * s, 0.1 - 0.0001 * i)])
    return [_summary("omega", _retune_times(omega), GOALS["omega"]),
            _summary("zeta", _retune_times(zeta), GOALS["zeta"]),
            _summary("three", _retune_times(three), GOALS["three"], worst=True)]


def _paced(seconds: float, channels: int, mode: str) -> dict:
    """Run a stream of ``channels`` at 1 kHz in real time for ``seconds``;
    ``mode``: "none" (no retunes), "designed" (a retune every tick, designs
    made before), "full" (a retune every tick, designed and realized then)."""
    ticks = int(seconds * RATE)
    period = 1.0 / RATE
    freq = 4.0 + 2.0 * np.abs(np.sin(np.linspace(0.0, 2 * math.pi, ticks)))
    retuner = Retuner(Family("ei", 0.05, 2, 1, RATE))
    pre = None
    if mode == "designed":
        pre = [SparseTaps(retuner.retune([(f * W, 0.0)])[1]) for f in freq]
    _, taps = retuner.retune([(freq[0] * W, 0.0)])
    stream = ShaperStream(SparseTaps(taps))
    u = np.zeros(channels)
    stream.set_input(u)
    late = 0
    c0 = time.process_time()
    start = time.perf_counter()
    for n in range(ticks):
        due = start + n * period
        now = time.perf_counter()
        if now < due:
            time.sleep(due - now)
        if mode == "full":
            stream.retune(SparseTaps(retuner.retune([(freq[n] * W, 0.0)])[1]))
        elif mode == "designed":
            stream.retune(pre[n])
        u[:] = math.sin(n * 1e-3)
        stream.set_input(u)
        stream.tick()
        if time.perf_counter() > due + period:
            late += 1
    cpu = time.process_time() - c0
    return {"mode": mode, "ticks": ticks, "cpu_s": cpu, "cpu_per_tick_us": 1e6 * cpu / ticks,
            "late_ticks": late, "kept": 1.0 - late / ticks,
            "pending_ticks": stream.pending_ticks}


def every_tick(quick: bool, channels: int = 64) -> dict:
    seconds = 2.0 if quick else 10.0
    runs = {m: _paced(seconds, channels, m) for m in ("none", "designed", "full")}
    base = runs["none"]["cpu_s"]
    return {"channels": channels, "seconds": seconds, "runs": list(runs.values()),
            "cpu_ratio_full": runs["full"]["cpu_s"] / base,
            "cpu_ratio_designed": runs["designed"]["cpu_s"] / base,
            "goal_ratio": GOALS["cpu_ratio"],
            "met": bool(runs["full"]["cpu_s"] / base <= GOALS["cpu_ratio"])}


def run(quick: bool = False) -> dict:
    """All cases; a JSON-ready dict with ``rows`` (the retune cases) and
    ``every_tick`` (the paced runs)."""
    return {"rows": retune_cases(quick), "every_tick": every_tick(quick)}


def _print(result: dict) -> None:
    print(f"{'case':8s} {'retunes':>8s} {'median ms':>10s} {'p99 ms':>8s} {'max ms':>8s} "
          f"{'goal ms':>8s}  judged  met")
    for r in result["rows"]:
        print(f"{r['case']:8s} {r['retunes']:8d} {r['median_ms']:10.3f} {r['p99_ms']:8.3f} "
              f"{r['max_ms']:8.3f} {r['goal_ms']:8.3f}  {r['judged']:6s}  {r['met']}")
    e = result["every_tick"]
    print(f"\n{e['channels']} channels at 1 kHz for {e['seconds']:g} s, paced in real time:")
    print(f"{'retunes':10s} {'CPU s':>7s} {'us/tick':>8s} {'late ticks':>10s} {'kept':>7s}")
    for r in e["runs"]:
        print(f"{r['mode']:10s} {r['cpu_s']:7.3f} {r['cpu_per_tick_us']:8.1f} "
              f"{r['late_ticks']:10d} {100 * r['kept']:6.2f}%")
    print(f"CPU ratio, a retune every tick (designed and realized then) / none: "
          f"{e['cpu_ratio_full']:.2f} (goal <= {e['goal_ratio']:g}: {e['met']})")
    print(f"CPU ratio, a retune every tick (designs made before) / none: "
          f"{e['cpu_ratio_designed']:.2f}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer retunes, 2 s paced runs")
    p.add_argument("--json", metavar="FILE", help="also write the result as JSON")
    args = p.parse_args(argv)
    result = run(args.quick)
    _print(result)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
