"""`make bench`: the project's speed and size figures, side by side with the peers, as one table.

    .venv/bin/python bench/bench.py [--repeat N] [--quick]

For each figure: the median, min and max of N repetitions on this machine, and where a peer
exists (the ``gmr`` package for GMM/GMR, scikit-learn for EM) the ratio measured in the same run.
``gmr`` is installed only for benchmarking (``pip install -e '.[bench]'``, which ``make bench``
does); the project never imports it. ``--quick`` runs fewer repetitions of the slow peers.
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.assist.controller import TNAssistController  # noqa: E402
from app.assist.presets import table1  # noqa: E402
from app.assist.reference import ReferenceTrajectory  # noqa: E402
from app.config import Scenario  # noqa: E402
from app.learn.dataset import common_time_base  # noqa: E402
from app.learn.gmr import gmr as project_gmr  # noqa: E402
from app.learn.model import learn_trajectory  # noqa: E402
from app.pipeline import record_scripted_trial, run_demo  # noqa: E402
from app.session import replace  # noqa: E402
from app.sim.world import World  # noqa: E402
from app.store import SessionStore, read_session  # noqa: E402


@dataclass
class Row:
    figure: str
    unit: str
    values: list[float]
    peer: str = ""
    ratio: float | None = None  # peer / project (> 1: the project is faster)
    target: str = ""
    met: bool | None = None

    @property
    def median(self) -> float:
        return statistics.median(self.values)


def timed(fn, repeat: int) -> list[float]:
    """Wall times [s] of ``repeat`` calls, with the garbage collector off while each runs (as
    ``timeit`` does): a full collection of this process's heap (both peers imported) takes
    ~50 ms and would land in a random repetition. The console freezes its start-up objects so
    that its collections take ~1 ms (see README, Performance)."""
    out = []
    for _ in range(repeat):
        gc.collect()
        gc.disable()
        try:
            t0 = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t0)
        finally:
            gc.enable()
    return out


def ten_second_demonstrations(n: int = 5) -> tuple[Scenario, list[tuple[np.ndarray, np.ndarray]]]:
    """n scripted demonstrations of about 10 s at 1 kHz (the issue's learning workload)."""
    base = Scenario()
    sc = Scenario.model_validate(
        {**base.model_dump(), "script": {**base.script.model_dump(), "duration": 9.3},
         "trial": {**base.trial.model_dump(), "time_limit": 14.0}}
    )  # fmt: skip
    world = World(sc)
    trials = []
    for i in range(n):
        rec = record_scripted_trial(sc, 0, i, world)
        trials.append((rec.t, rec.signals["master_xy"]))
    return sc, trials


def loop_figures(rows: list[Row], repeat: int) -> None:
    sc = Scenario()
    world = World(sc)
    trials = []
    for i in range(5):
        rec = record_scripted_trial(sc, 0, i, world)
        trials.append((rec.t, rec.signals["master_xy"]))
    model = learn_trajectory(trials, sc.learn)
    table = ReferenceTrajectory(model, sc.control.heading_speed).table(sc.control.dt)
    sc10 = sc.model_copy(update={"trial": sc.trial.model_copy(update={"time_limit": 10.0})})
    world10 = World(sc10)

    def assisted_run() -> None:  # T<N ST=1 never reaches B: the run lasts the full 10 s
        world10.reset("assisted", controller=TNAssistController(table, table1("T<N", 1)))
        while not world10.done:
            world10.step()

    per_step = [1e6 * v / 10_000 for v in timed(assisted_run, repeat)]
    rows.append(Row("assisted step, full loop at 1 kHz (10 s run)", "us", per_step,
                    target="<= 10", met=statistics.median(per_step) <= 10))  # fmt: skip
    rows.append(Row("  10 s assisted run", "s", [v * 1e-2 for v in per_step],
                    target="<= 0.1", met=statistics.median(per_step) * 1e-2 <= 0.1))  # fmt: skip
    rows.append(Row("  real-time factor", "x", [1e3 / v for v in per_step]))
    steps = len(record_scripted_trial(sc, 0, 0, world).t)
    demo = [1e6 * v / steps for v in timed(lambda: record_scripted_trial(sc, 0, 0, world), repeat)]
    rows.append(Row("demonstration step, scripted therapist (DFR)", "us", demo))


def gmr_figures(rows: list[Row], repeat: int, quick: bool) -> None:
    import gmr as peer

    sc, trials = ten_second_demonstrations()
    model = learn_trajectory(trials, sc.learn)
    table = ReferenceTrajectory(model, sc.control.heading_speed).table(sc.control.dt)
    # the same GMM parameters over [x1, x2, t]; gmr conditions on column 2 (time)
    gmm = peer.GMM(
        n_components=model.n_components, priors=model.priors, means=model.means,
        covariances=model.covariances,
    )  # fmt: skip
    t_query = 0.4 * model.duration
    count = 100_000
    ours = [1e6 * v / count for v in timeit.repeat(lambda: table.row(4000), number=count,
                                                    repeat=repeat)]  # fmt: skip
    one = np.array([[t_query]])
    theirs = [
        1e6 * v / 200 for v in timeit.repeat(lambda: gmm.predict([2], one), number=200,
                                             repeat=repeat)
    ]  # fmt: skip
    ratio = statistics.median(theirs) / statistics.median(ours)
    rows.append(Row("GMR in the loop: per-step query (1 kHz table row)", "us", ours,
                    "gmr predict, 1 point", ratio, ">= 250x", ratio >= 250))  # fmt: skip
    direct = [
        1e6 * v / 2000
        for v in timeit.repeat(
            lambda: project_gmr(model.priors, model.means, model.covariances,
                                np.array([t_query]), None), number=2000, repeat=repeat)
    ]  # fmt: skip
    ratio = statistics.median(theirs) / statistics.median(direct)
    rows.append(Row("  (GMR mean of 1 point computed directly, no table)", "us", direct,
                    "gmr predict, 1 point", ratio))  # fmt: skip

    times = np.linspace(0.0, model.duration, 10_000)
    batch = timed(lambda: model.regress(times), repeat)
    peer_means = timed(lambda: gmm.predict([2], times[:, None]), repeat)
    ratio = statistics.median(peer_means) / statistics.median(batch)
    rows.append(Row("GMR batch of 10,000 times, means + covariances", "ms",
                    [1e3 * v for v in batch], "gmr predict (means only)", ratio,
                    "no slower", ratio >= 1.0))  # fmt: skip

    # gmr's covariances: one condition().to_mvn() per time (also used for the agreement)
    sub = times[:: (10 if quick else 1)]
    means, covs = np.empty((len(sub), 2)), np.empty((len(sub), 2, 2))
    t0 = time.perf_counter()
    for i, t in enumerate(sub):
        mvn = gmm.condition([2], [t]).to_mvn()
        means[i], covs[i] = mvn.mean, mvn.covariance
    loop = (time.perf_counter() - t0) * len(times) / len(sub)
    label = "  gmr condition().to_mvn() loop, 10,000 times" + (" (from 1,000)" if quick else "")
    rows.append(Row(label, "ms", [1e3 * loop]))
    rows.append(Row("  ratio: gmr's covariance loop / project's batch", "x",
                    [loop / statistics.median(batch)]))  # fmt: skip

    # agreement on the same GMM parameters
    res = model.regress(sub)
    diff_mean = float(np.max(np.abs(means - res.mean)))
    diff_cov = float(np.max(np.abs(covs - res.covariance)))
    rows.append(Row("agreement with gmr: max |mean difference|", "m", [diff_mean], "", None,
                    "<= 1e-9", diff_mean <= 1e-9))  # fmt: skip
    rows.append(Row("agreement with gmr: max |covariance difference|", "m^2", [diff_cov], "",
                    None, "<= 1e-9", diff_cov <= 1e-9))  # fmt: skip

    # learning from 5 demonstrations of ~10 s at 1 kHz
    def ours_learn() -> None:
        m = learn_trajectory(trials, sc.learn)
        ReferenceTrajectory(m, sc.control.heading_speed).table(sc.control.dt)  # the tube is on m

    learn_s = timed(ours_learn, repeat)
    full = np.vstack([np.column_stack([xy, t]) for t, xy in trials])  # x1, x2, t at 1 kHz
    peer_repeat = 1 if quick else 3
    peer_fit = timed(
        lambda: peer.GMM(model.n_components, random_state=0).from_samples(full), peer_repeat
    )
    ratio = statistics.median(peer_fit) / statistics.median(learn_s)
    met = statistics.median(learn_s) <= 0.1
    rows.append(Row(f"learning: 5 demos ({len(full) // 1000}k samples) -> model, table, tube",
                    "ms", [1e3 * v for v in learn_s], "gmr GMM.from_samples (full rate)",
                    ratio, "<= 100 ms", met))  # fmt: skip
    fit_data = common_time_base(trials, sc.learn.fit_rate_hz).data  # what the project fits
    same = timed(
        lambda: peer.GMM(model.n_components, random_state=0).from_samples(fit_data), peer_repeat
    )
    rows.append(Row(f"  gmr on the project's own {sc.learn.fit_rate_hz:g} Hz data set", "ms",
                    [1e3 * v for v in same], "gmr GMM.from_samples (same data)",
                    statistics.median(same) / statistics.median(learn_s)))  # fmt: skip
    from sklearn.mixture import GaussianMixture

    sk = timed(
        lambda: GaussianMixture(model.n_components, covariance_type="full",
                                random_state=0).fit(full), peer_repeat)  # fmt: skip
    rows.append(Row("  scikit-learn GaussianMixture on the full-rate data", "ms",
                    [1e3 * v for v in sk], "sklearn (full rate)",
                    statistics.median(sk) / statistics.median(learn_s)))  # fmt: skip
    rows.append(Row(f"  (the project fits on the {sc.learn.fit_rate_hz:g} Hz time base: "
                    f"{len(fit_data)} samples)", "", [float(len(fit_data))]))  # fmt: skip


def session_figures(rows: list[Row], repeat: int) -> None:
    """A session is a folder (an index and a file per recording): the whole default demo saved
    into a new folder and read back (every recording's signals read, as the old single file
    was), the folder's size, and storing one more run into it (only that run and the index)."""
    session = run_demo(Scenario(), seed=0, name="bench")
    saves, loads, more = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeat):
            store = SessionStore(Path(tmp) / f"s{i}")
            saves += timed(lambda store=store: store.save(session), 1)
            path = store.path("bench")
            size = sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) / 1e6

            def load_all(path=path) -> None:
                for _, rec in read_session(path).recordings():
                    rec.master_xy  # noqa: B018 - the signals read from their file

            loads += timed(load_all, 1)
            grown = replace(session, runs=[*session.runs, replace(session.runs[-1], id=99)])
            more += timed(lambda store=store, grown=grown: store.save(grown), 1)
    both = [1e3 * (a + b) for a, b in zip(saves, loads, strict=True)]
    rows.append(Row("session save + load (default demo, a folder)", "ms", both, target="<= 500",
                    met=statistics.median(both) <= 500))  # fmt: skip
    rows.append(Row("  save (every file new)", "ms", [1e3 * v for v in saves]))
    rows.append(Row("  load + validate (every signal read)", "ms", [1e3 * v for v in loads]))
    rows.append(Row("  store one more run (that run and the index)", "ms",
                    [1e3 * v for v in more], target="<= 50",
                    met=statistics.median(more) <= 0.05))  # fmt: skip
    rows.append(Row("session folder size", "MB", [size], target="<= 10", met=size <= 10))


PEAK_RSS = (
    "import atexit, runpy, sys\n"
    "def peak():\n"
    "    for line in open('/proc/self/status'):\n"
    "        if line.startswith('VmHWM:'):\n"
    "            print('PEAK_RSS_KB', line.split()[1], file=sys.stderr)\n"
    "atexit.register(peak)\n"
    "sys.argv = ['app', *sys.argv[1:]]\n"
    "runpy.run_module('app', run_name='__main__')\n"
)


def memory_figures(rows: list[Row]) -> None:
    """Peak RSS of the demo measured inside its own process (VmHWM): a child's ru_maxrss would
    include the bench's memory at the fork."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        done = subprocess.run(
            [sys.executable, "-c", PEAK_RSS, "demo", "--out", str(Path(tmp) / "demo.json")],
            cwd=ROOT, capture_output=True, text=True, timeout=600,
        )  # fmt: skip
        wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"python -m app demo failed: {done.stderr.strip()[-500:]}")
    kb = [line.split()[1] for line in done.stderr.splitlines() if line.startswith("PEAK_RSS_KB")]
    rows.append(Row("python -m app demo: peak memory (RSS)", "MB", [int(kb[-1]) / 1024]))
    rows.append(Row("python -m app demo: wall time", "s", [wall]))


def print_table(rows: list[Row]) -> None:
    print(f"# {datetime.now(UTC):%Y-%m-%d %H:%M} UTC, {platform.node() or 'this machine'}: "
          f"{os.cpu_count()} cores, Python {platform.python_version()}, "
          f"{platform.machine()}")  # fmt: skip
    head = (f"{'figure':<60} {'unit':>4} {'median':>10} {'min':>10} {'max':>10} "
            f"{'peer/ours':>10}  {'target':<10} met")  # fmt: skip
    print(head)
    print("-" * len(head))
    for r in rows:
        ratio = f"{r.ratio:9.1f}x" if r.ratio is not None else ""
        met = {True: "yes", False: "NO", None: ""}[r.met]
        lo, hi = min(r.values), max(r.values)
        print(f"{r.figure:<60} {r.unit:>4} {r.median:>10.4g} {lo:>10.4g} {hi:>10.4g} "
              f"{ratio:>10}  {r.target:<10} {met}")  # fmt: skip
        if r.peer:
            print(f"{'    peer: ' + r.peer:<60}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="repetitions per figure")
    parser.add_argument("--quick", action="store_true", help="fewer runs of the slow peers")
    args = parser.parse_args()
    try:
        import gmr  # noqa: F401
    except ImportError:
        sys.exit("bench: the peer package gmr is missing: pip install -e '.[bench]' (make bench)")
    from console_figures import console_figures

    rows: list[Row] = []
    sections = (
        ("1 kHz loop", lambda: loop_figures(rows, args.repeat)),
        ("GMR and learning", lambda: gmr_figures(rows, args.repeat, args.quick)),
        ("session I/O", lambda: session_figures(rows, args.repeat)),
        ("console", lambda: console_figures(rows, Row)),
        ("memory", lambda: memory_figures(rows)),
    )
    failed = []
    for name, run in sections:  # a failing section is reported; the others' figures stay
        try:
            run()
        except Exception as e:
            failed.append(name)
            rows.append(Row(f"{name}: FAILED ({type(e).__name__}: {e})"[:60], "", [float("nan")]))
    print_table(rows)
    if failed:
        sys.exit(f"bench: sections failed: {', '.join(failed)}")


if __name__ == "__main__":
    main()
