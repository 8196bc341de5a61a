"""Latency of the Prolog knowledge layer as the agents use it (``make bench``).

Plan at episode start, replan from mid-episode facts, a closure cold (a Prolog call) and
cached (a dict lookup), and the per-step termination check: medians over many calls. And
the command a user types, ``hdreprel plan taxi --passengers 3``, from process start to exit
(Python, the package, the Prolog engine and files, the environment's reset, the plan): the
target is under 0.5 s, which a torch import alone (2.3 s here) would break.

Then what the depth guard of issue 39 costs (prolog/source.pl: no term nested deeper than
1,000 crosses the bridge either way): bridge:handle/2 timed in swipl on the same requests
with the guard and without it: the bridge and taxi.pl of GUARD_BASE, the commit before the
guard, taken from git (skipped outside a git checkout), each in its own swipl process, the
two alternating three times so that neither gets the warmer machine; and the time to load a
domain of 10,000 tasks, with a method each and without (10,000 problems, each named with its
clause), which took minutes when each problem re-read the file, against the 30 s every
request is allowed.
"""

from __future__ import annotations

import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from machine import machine_line

from hdreprel.knowledge import Domain, DomainLoadError, load_domain
from hdreprel.paths import domains_dir, prolog_dir

ROOT = Path(__file__).resolve().parents[1]
GUARD_BASE = "41d3d583f4519623d5715a603c79daf0c84295a0"
"""The last commit before the depth guard (issue 39): its bridge is the guard's baseline."""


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


GUARD_BENCH = r"""
:- use_module(library(http/json)).

% Median microseconds (CPU) per bridge:handle/2 call of each request, printed as `name|us`;
% a warm-up round first.
guard_bench(Bridge, Taxi, Calls) :-
    use_module(Bridge),
    bridge:bridge_setup,
    domain:load_domain(Taxi, taxi, []),
    Facts = ["taxi_at(cell(3,3))", "at(p1,g)", "dest(p1,y)", "at(p2,y)", "dest(p2,b)",
             "at(p3,b)", "dest(p3,r)"],
    Requests = [ "plan taxi, 3 passengers"-_{op: "plan", domain: "taxi", facts: Facts,
                                           task: "deliver_all", time_limit: 1},
                 "groundings + status, taxi 3"-_{op: "groundings", domain: "taxi",
                                                 facts: Facts, known: []},
                 "termination check taxi"-_{op: "terminated", domain: "taxi",
                                            option: "pick(p1)", facts: Facts} ],
    maplist(request_text, Requests, Texts),
    maplist(request_us(Calls), Texts, _),
    maplist(request_us(Calls), Texts, Us),
    forall(nth1(I, Texts, Name-_), ( nth1(I, Us, U), format("~w|~4f~n", [Name, U]) )).

request_text(Name-Dict, Name-Text) :-
    with_output_to(string(Text), json_write_dict(current_output, Dict, [width(0)])).

request_us(Calls, _-Text, Us) :-
    findall(U, ( between(1, 5, _),
                 statistics(cputime, T0),
                 forall(between(1, Calls, _), bridge:handle(Text, _)),
                 statistics(cputime, T1),
                 U is (T1 - T0) / Calls * 1e6 ), Us0),
    msort(Us0, [_, _, Us|_]).
"""


def guard_costs(calls: int, rounds: int = 3) -> list[tuple[str, float, float]] | None:
    """(request, CPU microseconds with the depth guard, without it): the median over
    ``rounds`` swipl processes of each, started in turn (with, without, with, ...); the
    bridge without it is GUARD_BASE's. None outside a git checkout that holds GUARD_BASE."""
    swipl = shutil.which("swipl") or "swipl"
    times: dict[str, dict[str, list[float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "before"
        old.mkdir()
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", GUARD_BASE, "prolog", "domains/taxi.pl"],
            capture_output=True,
        )
        if archive.returncode != 0:
            return None
        subprocess.run(["tar", "-x", "-C", str(old)], input=archive.stdout, check=True)
        script = Path(tmp) / "guard_bench.pl"
        script.write_text(GUARD_BENCH)
        trees = {
            "with": (prolog_dir(), domains_dir()),
            "without": (old / "prolog", old / "domains"),
        }
        for _ in range(rounds):
            for mode, (prolog, domains) in trees.items():
                goal = f"guard_bench('{prolog / 'bridge.pl'}', '{domains / 'taxi.pl'}', {calls})"
                out = subprocess.run(
                    [swipl, "-q", "-g", goal, "-t", "halt", str(script)],
                    check=True,
                    capture_output=True,
                    text=True,
                ).stdout
                for line in out.splitlines():
                    name, us = line.split("|")
                    times.setdefault(name, {}).setdefault(mode, []).append(float(us))
    return [
        (name, statistics.median(t["with"]), statistics.median(t["without"]))
        for name, t in times.items()
    ]


def many_tasks_file(folder: Path, tasks: int, methods: bool) -> Path:
    """domains/taxi.pl as module ``manytasks``, with ``tasks`` more tasks, each with a method
    that delivers every passenger (``methods``) or with none."""
    text = (domains_dir() / "taxi.pl").read_text().replace("module(taxi,", "module(manytasks,")
    first_task = 'task(deliver_all, "Deliver every passenger to its destination").'
    more_tasks = "".join(f'\ntask(t{i}, "task {i}").' for i in range(tasks))
    text = text.replace(first_task, first_task + more_tasks)
    if methods:
        first_method = "method(deliver_all, all_delivered,"
        more_methods = "".join(f"method(t{i}, via, [], [deliver_all]).\n" for i in range(tasks))
        text = text.replace(first_method, more_methods + first_method)
    file = folder / f"manytasks_{'methods' if methods else 'none'}.pl"
    file.write_text(text)
    return file


def load_seconds(file: Path) -> tuple[float, int]:
    """Seconds one load of ``file`` takes, and the problems it reports."""
    t0 = time.perf_counter()
    try:
        load_domain(file)
        problems = 0
    except DomainLoadError as e:
        problems = len(e.problems)
    return time.perf_counter() - t0, problems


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
    print("Depth guard on every term crossing the bridge (median CPU microseconds per")
    print(f"bridge:handle/2 call, with it and at {GUARD_BASE[:7]} before it, 3 processes each)")
    costs = guard_costs(2000)
    if costs is None:
        print(f"  skipped: {ROOT} is no git checkout holding {GUARD_BASE[:7]}")
    for name, with_guard, without in costs or []:
        extra = with_guard - without
        print(
            f"  {name:<42} {with_guard:9.1f} {without:9.1f}  "
            f"{extra:+.1f} us ({100 * extra / without:+.1f} %)"
        )
    with tempfile.TemporaryDirectory() as tmp:
        for methods in (True, False):
            seconds, problems = load_seconds(many_tasks_file(Path(tmp), 10_000, methods))
            what = "a method each" if methods else f"no methods ({problems:,} problems)"
            print(f"load a domain of 10,000 tasks, {what}: {seconds:.2f} s (limit 30 s)")


if __name__ == "__main__":
    main()
