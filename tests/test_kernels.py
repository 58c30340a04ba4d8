"""The checks that depend on the last bits of floating-point results, run in processes of their
own under other OpenBLAS kernels and thread counts, as on other machines: each must pass, each
kernel must really be the one used, and the kernels must really give other bits (else the
tolerances would go untested)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from default_session import differences, largest_differences

ROOT = Path(__file__).resolve().parents[1]
KERNELS = [(kernel, threads) for threads in (1, 2) for kernel in ("Haswell", "Sandybridge",
                                                                   "Prescott")]  # fmt: skip
# what OpenBLAS reports for each: its dynamic build runs Prescott's kernels under the name Katmai
REPORTED = {"Haswell": "Haswell", "Sandybridge": "Sandybridge", "Prescott": "Katmai"}
# the tests whose results a kernel or a thread count could change: against stored numbers, or
# bit for bit within one process (the same steps run twice, threads limited or not)
CHECKS = [
    "tests/test_active_child.py::test_default_session_gives_todays_numbers",
    "tests/test_active_child.py::test_default_session_metrics_are_the_paper_only_programs",
    "tests/test_sweep.py::test_run_case_rows_are_the_pipeline_metrics",
    "tests/test_learning.py::test_em_recovers_known_components_and_is_deterministic",
    "tests/test_gmr.py::test_table_matches_gmr_on_its_grid_and_holds_after_the_end",
    "tests/test_world.py::test_a_reused_world_gives_the_same_trial_as_a_fresh_one",
]
# in the child process: the BLAS libraries as loaded, the default session's numbers, the checks
CHILD = """
import json, sys
sys.path.insert(0, "tests")
import pytest
from threadpoolctl import threadpool_info
from default_session import compute
blas = [{"architecture": i.get("architecture"), "threads": i["num_threads"],
         "library": i["filepath"]} for i in threadpool_info() if i["internal_api"] == "openblas"]
with open(sys.argv[1], "w") as f:
    json.dump({"blas": blas, "snapshot": compute()}, f)
sys.exit(pytest.main(["-q", "-p", "no:cacheprovider", *sys.argv[2:]]))
"""


def _run(kernel: str, threads: int, out: Path) -> subprocess.CompletedProcess:
    env = os.environ | {"OPENBLAS_CORETYPE": kernel, "OPENBLAS_NUM_THREADS": str(threads)}
    return subprocess.run(
        [sys.executable, "-c", CHILD, str(out), *CHECKS], cwd=ROOT, env=env,
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip


@pytest.mark.slow
def test_checks_pass_under_other_blas_kernels_and_thread_counts(tmp_path):
    outs = {k: tmp_path / f"{k[0]}-{k[1]}.json" for k in KERNELS}
    with ThreadPoolExecutor(2) as pool:  # two at a time: the machines have 2 cores
        done = dict(zip(KERNELS, pool.map(lambda k: _run(*k, outs[k]), KERNELS), strict=True))
    snapshots = {}
    for (kernel, threads), proc in done.items():
        assert proc.returncode == 0, f"{kernel}, {threads} thread(s):\n{proc.stdout}{proc.stderr}"
        found = json.loads(outs[kernel, threads].read_text())
        assert found["blas"], "no OpenBLAS loaded"
        for lib in found["blas"]:  # numpy's and scipy's: each honours the variables
            assert (lib["architecture"], lib["threads"]) == (REPORTED[kernel], threads), lib
        snapshots[kernel, threads] = found["snapshot"]
    first = snapshots[KERNELS[0]]
    print("\nlargest differences from Haswell, 1 thread (model and signals absolute, in their")
    print("units; metrics relative):")
    for key, snap in snapshots.items():
        assert differences(snap, first) == []  # within the tolerances of each other too
        print(f"  {key[0]:>11s}, {key[1]} thread(s): ", end="")
        print(", ".join(f"{k} {v:.1e}" for k, v in largest_differences(snap, first).items()))
    assert any(snap != first for snap in snapshots.values()), (
        "every kernel gave the same bits: this test no longer shows that the tolerances are "
        "needed; pick kernels that differ (OPENBLAS_CORETYPE)"
    )
