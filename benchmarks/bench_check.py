"""``hdreprel check`` on every shipped domain: 10K environment steps per task.

Usage: ``python benchmarks/bench_check.py [--steps 10000]``. The target (issue 26): each shipped
domain checked with 0 disagreements in under 30 s, all of its tasks together; and the 300-step
check that ``train`` runs first, in under a second per task.
"""

from __future__ import annotations

import argparse
import time

from machine import machine_line

from hdreprel.declarations import bundled_domains
from hdreprel.envs.check import DEFAULT_STEPS, PREFLIGHT_STEPS, check_domain

TARGET_SECONDS = 30.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="steps per task")
    args = parser.parse_args()
    print(machine_line("none (no torch)"))
    print(f"{'domain':<12} {'tasks':>5} {'steps':>8} {'disagree':>8} {'seconds':>8}  "
          f"target < {TARGET_SECONDS:g} s; preflight s/task")  # fmt: skip
    for domain in bundled_domains():
        check_domain(domain, steps=1)  # load and import once, outside the timing
        start = time.perf_counter()
        report = check_domain(domain, steps=args.steps)
        seconds = time.perf_counter() - start
        start = time.perf_counter()
        check_domain(domain, steps=PREFLIGHT_STEPS)
        preflight = (time.perf_counter() - start) / len(report.tasks)
        steps = sum(t.steps for t in report.tasks)
        verdict = "ok" if seconds < TARGET_SECONDS and not report.disagreements else "MISSED"
        print(
            f"{domain:<12} {len(report.tasks):>5} {steps:>8,} {len(report.disagreements):>8} "
            f"{seconds:>8.1f}  {verdict}; {preflight:.2f}"
        )


if __name__ == "__main__":
    main()
