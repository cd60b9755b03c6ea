# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The retune cases of bench_retune.py in two checkouts of the package, finely interleaved.

Run:  .venv/bin/python benchmarks/compare_retune.py BEFORE AFTER [--passes N]

BEFORE and AFTER are checkouts of the repository (e.g. ``git worktree add /tmp/before main``),
of the layered layout or of the flat one before it.
Both packages load into one process (copied under other names); blocks of retunes (50 of
the omega case, 5 of the others) alternate between them, so that a shared machine's load
falls on both alike, where runs one after the other differ by tens of percent.  Prints the
median CPU time of a retune (design + realization + switch, as ``bench_retune`` times
it) of each and their ratio.
"""
from __future__ import annotations

import argparse
import importlib
import math
import os
import shutil
import statistics
import sys
import tempfile
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')   # before numpy, as the package sets it

import numpy as np  # noqa: E402

W = 2.0 * math.pi
RATE = 1000.0


def cases() -> dict:
    """Return the sequences of bench_retune's cases and the block size of each."""
    up = np.round(np.arange(0.0, 0.3001, 0.01), 4)
    down = np.round(np.arange(0.295, 0.0, -0.01), 4)
    zetas = np.concatenate([up, down])
    three = [[(4 * W * s, 0.02 + 0.0001 * i), (11 * W * s, 0.05 + 0.0001 * i),
              (23 * W * s, 0.1 - 0.0001 * i)]
             for i, s in enumerate(1.0 + 0.2 * np.arange(101) / 100)]
    return {'omega': ([[(f * W, 0.0)] for f in np.linspace(4.0, 6.0, 1001)], 50),
            'zeta': ([[(5.0 * W * (1.0 + 1e-4 * i), float(z))] for i, z in enumerate(zetas)], 5),
            'three': (three, 5)}


def _module(package: str, name: str):
    """Return the module ``name`` of ``package``, in ``core`` (layered) or on top (older)."""
    try:
        return importlib.import_module(f'{package}.core.{name}')
    except ModuleNotFoundError:
        return importlib.import_module(f'{package}.{name}')


class Run:
    """One retune sequence in one package: a Retuner and a stream of 6 channels."""

    def __init__(self, package: str, first) -> None:
        retune = _module(package, 'retune')
        self.stream_mod = _module(package, 'stream')
        self.retuner = retune.Retuner(retune.Family('ei', 0.05, 2, 1, RATE))
        _, taps = self.retuner.retune(first)
        self.stream = self.stream_mod.ShaperStream(self.stream_mod.SparseTaps(taps))
        self.u = np.zeros(6)
        self.stream.set_input(self.u)
        self.stream.tick()

    def block(self, modes_list) -> list[float]:
        """Return the CPU seconds of each retune of ``modes_list``."""
        cpu = []
        for modes in modes_list:
            c0 = time.thread_time()
            _, taps = self.retuner.retune(modes)
            self.stream.retune(self.stream_mod.SparseTaps(taps))
            cpu.append(time.thread_time() - c0)
            self.u += 1e-3
            self.stream.set_input(self.u)
            self.stream.tick()
        return cpu


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('before')
    parser.add_argument('after')
    parser.add_argument('--passes', type=int, default=3)
    args = parser.parse_args(argv)
    scratch = tempfile.mkdtemp(prefix='compare_retune_')
    try:
        for i, tree in enumerate((args.before, args.after)):
            shutil.copytree(os.path.join(tree, 'zshaper_ros'), os.path.join(scratch, f'tree{i}'))
        sys.path.insert(0, scratch)
        for name, (seq, size) in cases().items():
            cpu = ([], [])
            for _ in range(args.passes):
                runs = [Run(f'tree{i}', seq[0]) for i in (0, 1)]
                for j in range(1, len(seq), size):
                    for i in ((0, 1) if (j // size) % 2 == 0 else (1, 0)):
                        cpu[i].extend(runs[i].block(seq[j:j + size]))
            a, b = (statistics.median(c) for c in cpu)
            print(f'{name:6s} median CPU per retune: before {1e3 * a:.3f} ms, after '
                  f'{1e3 * b:.3f} ms, after/before {b / a:.3f} ({len(cpu[0])} retunes each)')
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
