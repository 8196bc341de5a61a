"""Latency of the Prolog knowledge layer as the agents use it (``make bench``).

Plan at episode start, replan from mid-episode facts, a closure cold (a Prolog call) and
cached (a dict lookup), and the per-step termination check: medians over many calls. And
the command a user types, ``hdreprel plan taxi --passengers 3``, from process start to exit
(Python, the package, the Prolog engine and files, the environment's reset, the plan): the
target is under 0.5 s, which a torch import alone (2.3 s here) would break.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from collections.abc import Callable

from machine import machine_line

from hdreprel.knowledge import Domain, load_domain


def median_us(fn: Callable[[], object], calls: int) -> float:
    for _ in range(min(50, calls)):
        fn()
    samples = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples) * 1e6


def command_seconds(argv: list[str], runs: int) -> float:
    """Median wall time of ``argv`` as a fresh process, start to exit (one warm-up run)."""
    samples = []
    for _ in range(runs + 1):
        t0 = time.perf_counter()
        subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples[1:])


def taxi_facts(n: int) -> list[str]:
    depots = "rgyb"
    facts = ["taxi_at(cell(3,3))"]
    for i in range(1, n + 1):
        facts += [f"at(p{i},{depots[i % 4]})", f"dest(p{i},{depots[(i + 1) % 4]})"]
    return facts


def cold_closure(domain: Domain, option: str) -> Callable[[], object]:
    def run() -> object:
        domain._closures.clear()  # force the Prolog call a first use makes
        return domain.closure(option)

    return run


def main() -> None:
    print(machine_line("none (no torch)"))
    taxi = load_domain("taxi")
    craft = load_domain("craftworld")
    craft_facts = [
        "agent_at(cell(4,4))",
        "at(rock,cell(0,1))",
        "at(hammer,cell(2,7))",
        "at(tree,cell(5,0))",
        "at(axe,cell(8,8))",
        "at(bread,cell(9,2))",
        "at(wood,cell(1,5))",
        "at(house,cell(6,6))",
        "at(wheat,cell(3,9))",
    ]
    mid = taxi_facts(3)
    mid = [f for f in mid if f != "at(p2,y)"] + ["in_taxi(p2)"]
    rows = [
        (
            "plan taxi, 1 passenger",
            median_us(lambda: taxi.plan(taxi_facts(1), "deliver_all"), 2000),
        ),
        (
            "plan taxi, 3 passengers",
            median_us(lambda: taxi.plan(taxi_facts(3), "deliver_all"), 2000),
        ),
        (
            "plan taxi, 10 passengers",
            median_us(lambda: taxi.plan(taxi_facts(10), "deliver_all"), 500),
        ),
        (
            "replan taxi, wrong passenger aboard",
            median_us(lambda: taxi.plan(mid, "deliver_all"), 2000),
        ),
        (
            "plan craftworld make_bread",
            median_us(lambda: craft.plan(craft_facts, "make_bread"), 2000),
        ),
        ("closure drop(p1), cold", median_us(cold_closure(taxi, "drop(p1)"), 2000)),
        ("closure go_to(axe), cold", median_us(cold_closure(craft, "go_to(axe)"), 1000)),
        ("closure drop(p1), cached", median_us(lambda: taxi.closure("drop(p1)"), 20000)),
        (
            "termination check taxi (per step)",
            median_us(lambda: taxi.terminated("pick(p1)", taxi_facts(3)), 5000),
        ),
        (
            "termination check craftworld (per step)",
            median_us(lambda: craft.terminated("go_to(axe)", craft_facts), 5000),
        ),
        (
            "groundings + status, taxi 3 (per step)",
            median_us(lambda: taxi.groundings(taxi_facts(3)), 5000),
        ),
        (
            "groundings + status, craftworld (per step)",
            median_us(lambda: craft.groundings(craft_facts), 5000),
        ),
    ]
    print("Prolog knowledge layer latency (median, microseconds)")
    for name, us in rows:
        print(f"  {name:<42} {us:9.1f}")
    plan = [sys.executable, "-m", "hdreprel.cli", "plan", "taxi", "--passengers", "3"]
    seconds = command_seconds(plan, 9)
    print(f"hdreprel plan taxi --passengers 3, start to exit: {seconds:.2f} s (median of 9)")


if __name__ == "__main__":
    main()
