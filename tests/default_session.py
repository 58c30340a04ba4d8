"""Today's numbers of the default session, stored to be compared with a tolerance.

``make reference`` (``python tests/default_session.py``) writes tests/data/default_session.json:
for the baseline, the 5 scripted demonstrations and the 6 Table 1 runs of the default scenario
(seed 0), every metric, the pick and drop times, the sample count and every signal every 50 ms
(and the last sample), plus the learnt model's parameters. Refresh it only after a change that
is meant to alter these numbers (docs/testing.md).

The numbers are compared with tolerances, never bit for bit: another CPU, BLAS kernel or thread
count changes their last bits (measured: 1e-14 in the model, 6e-14 relative in the metrics, one
float32 step of one stored sample; docs/testing.md). tests/tolerances.py says what each
tolerance stands for.
"""

from __future__ import annotations

import json
import math
import platform
import subprocess
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from tolerances import (
    FORCE_TOL,
    LOG_LIKELIHOOD_REL,
    METRIC_ABS,
    METRIC_REL,
    MODEL_TOL,
    POSITION_TOL,
    TIME_TOL,
)

PATH = Path(__file__).parent / "data" / "default_session.json"
SUBSAMPLE = 0.05  # [s] one stored sample every 50 ms of the 1 kHz recordings
# Digits written: 9 give a float32 signal exactly; 12 give the float64 times to 1e-11 s.
DIGITS = {"t": 12, "phase": 12}
FLOAT32_DIGITS = 9

# every array a Recording holds, by its unit
SIGNAL_TOL = {
    "t": TIME_TOL,
    "phase": TIME_TOL,
    **{name: POSITION_TOL for name in ("master_xy", "slave_xy", "token_xy", "handle_xy",
                                       "target_xy", "x_des_xy", "dev_tn")},
    **{name: FORCE_TOL for name in ("f_child_xy", "f_master_xy", "f_therapist_xy",
                                    "f_child_tn", "f_therapist_tn")},
}  # fmt: skip


def _subsample(t: np.ndarray) -> np.ndarray:
    """Indices of one sample every SUBSAMPLE seconds, and the last."""
    step = max(1, round(SUBSAMPLE / float(t[1] - t[0]))) if len(t) > 1 else 1
    return np.unique(np.r_[np.arange(0, len(t), step), len(t) - 1])


def _rounded(x: Any, digits: int) -> Any:
    """``x`` (a number or a list of them) to ``digits`` significant digits."""
    return [_rounded(v, digits) for v in x] if isinstance(x, list) else float(f"{x:.{digits}g}")


def _recording(rec: Any) -> dict[str, Any]:
    idx = _subsample(rec.t)
    signals = {}
    for name, value in rec:
        if isinstance(value, np.ndarray):
            if name not in SIGNAL_TOL:
                raise KeyError(f"no tolerance for the signal {name!r}: add one to SIGNAL_TOL")
            digits = DIGITS.get(name, FLOAT32_DIGITS)
            signals[name] = [_rounded(row, digits) for row in value[idx].tolist()]
    return {
        "n_samples": len(rec.t),
        "pick_time": rec.pick_time,
        "drop_time": rec.drop_time,
        "metrics": rec.metrics.model_dump(),
        "signals": signals,
    }


def snapshot(session: Any) -> dict[str, Any]:
    """The numbers of a session compared with the reference (JSON-ready)."""
    m = session.model
    model = {name: np.asarray(getattr(m, name)).tolist() for name in MODEL_TOL}
    model |= {"n_iter": m.n_iter, "log_likelihood": m.log_likelihood}
    return {
        "model": model,
        "baseline": _recording(session.baseline),
        "trials": [_recording(t) for t in session.trials],
        "runs": [_recording(r) for r in session.runs],
    }


def _recordings(snap: Mapping[str, Any]) -> Iterator[tuple[str, Mapping[str, Any]]]:
    yield "baseline", snap["baseline"]
    for kind in ("trials", "runs"):
        for i, rec in enumerate(snap[kind]):
            yield f"{kind}[{i}]", rec


def _close(got: Any, want: Any, abs_tol: float, rel_tol: float = 0.0) -> bool:
    """Booleans, integers and None exactly; floats within the tolerances."""
    if isinstance(want, bool) or isinstance(got, bool) or want is None or got is None:
        return got is want
    if isinstance(want, int) and isinstance(got, int):
        return got == want
    return math.isclose(got, want, rel_tol=rel_tol, abs_tol=abs_tol)


def metric_differences(got: Mapping[str, Any], want: Mapping[str, Any], where: str) -> list[str]:
    """Metrics of ``want`` that ``got`` lacks or gives otherwise (METRIC_REL, METRIC_ABS)."""
    out = []
    for name, w in want.items():
        if name not in got:
            out.append(f"{where}: metric {name} is gone")
        elif not _close(got[name], w, METRIC_ABS, METRIC_REL):
            out.append(f"{where}: metric {name} = {got[name]!r}, reference {w!r}")
    return out


def differences(got: Mapping[str, Any], want: Mapping[str, Any]) -> list[str]:
    """Every number of ``got`` off ``want`` by more than its tolerance, one line each (empty
    when they agree). Metrics added since the reference was written are not compared."""
    out = []
    for name, tol in MODEL_TOL.items():
        d = np.max(np.abs(np.subtract(got["model"][name], want["model"][name])))
        if not d <= tol:
            out.append(f"model: {name} differ by {d:.3g} (tolerance {tol:g})")
    n_iter, n_want = got["model"]["n_iter"], want["model"]["n_iter"]
    if n_iter != n_want:  # a count: exactly
        out.append(f"model: {n_iter} EM iterations, reference {n_want}")
    ll, ll_want = got["model"]["log_likelihood"], want["model"]["log_likelihood"]
    if not math.isclose(ll, ll_want, rel_tol=LOG_LIKELIHOOD_REL):
        out.append(f"model: log-likelihood {ll!r}, reference {ll_want!r}")
    mine, theirs = dict(_recordings(got)), dict(_recordings(want))
    if mine.keys() != theirs.keys():
        return [*out, f"recordings {sorted(mine)}, reference {sorted(theirs)}"]
    for where, w in theirs.items():
        g = mine[where]
        if g["n_samples"] != w["n_samples"]:
            out.append(f"{where}: {g['n_samples']} samples, reference {w['n_samples']}")
            continue
        for event in ("pick_time", "drop_time"):
            if not _close(g[event], w[event], TIME_TOL):
                out.append(f"{where}: {event} {g[event]!r}, reference {w[event]!r}")
        out += metric_differences(g["metrics"], w["metrics"], where)
        if g["signals"].keys() != w["signals"].keys():
            out.append(f"{where}: signals {sorted(g['signals'])}, reference {sorted(w['signals'])}")
            continue
        for name, values in w["signals"].items():
            d = np.max(np.abs(np.subtract(g["signals"][name], values)), initial=0.0)
            if not d <= SIGNAL_TOL[name]:
                out.append(f"{where}: {name} differs by {d:.3g} (tolerance {SIGNAL_TOL[name]:g})")
    return out


def largest_differences(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, float]:
    """The largest difference between two snapshots, for reports: of the model's arrays and of
    the signals (absolute, in their units), and of the metrics (relative)."""
    out = {
        name: float(np.max(np.abs(np.subtract(a["model"][name], b["model"][name]))))
        for name in MODEL_TOL
    }
    rel, signal = 0.0, 0.0
    recs_b = dict(_recordings(b))
    for where, rec in _recordings(a):
        for name, x in rec["metrics"].items():
            y = recs_b[where]["metrics"].get(name)
            if isinstance(x, float) and isinstance(y, float) and x != y:
                rel = max(rel, abs(x - y) / max(abs(x), abs(y)))
        for name, x in rec["signals"].items():
            d = np.abs(np.subtract(x, recs_b[where]["signals"][name]))
            signal = max(signal, float(np.max(d, initial=0.0)))
    out["metrics (relative)"] = rel
    out["signals every 50 ms"] = signal
    return out


def about() -> dict[str, Any]:
    """Where and with what a snapshot was computed."""
    from importlib.metadata import version

    from threadpoolctl import threadpool_info

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).parent, check=True).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        commit = None
    packages = ("numpy", "scipy", "scikit-learn", "pymunk")
    return {
        "written_by": "make reference (tests/default_session.py)",
        "commit": commit,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "packages": {name: version(name) for name in packages},
        "blas": sorted(
            {
                f"{i['internal_api']} {i.get('architecture')}"
                for i in threadpool_info()
                if i["user_api"] == "blas"
            }
        ),  # fmt: skip
    }


def compute() -> dict[str, Any]:
    """The snapshot of the default session, computed in this process."""
    from app.config import Scenario
    from app.pipeline import run_demo

    return snapshot(run_demo(Scenario(), seed=0, name="demo"))


def main() -> None:
    """Write the reference file from this program."""
    data = {"about": about(), **compute()}
    arrays = []  # written one signal a line
    for _, rec in _recordings(data):
        for name, values in rec["signals"].items():
            rec["signals"][name] = f"@{len(arrays)}@"
            arrays.append(json.dumps(values))
    text = json.dumps(data, indent=1)
    for i, line in enumerate(arrays):
        text = text.replace(f'"@{i}@"', line, 1)
    PATH.write_text(text + "\n")
    print(f"wrote {PATH} ({PATH.stat().st_size // 1024} KiB)", file=sys.stderr)


if __name__ == "__main__":
    main()
