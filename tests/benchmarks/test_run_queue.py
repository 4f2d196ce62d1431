"""benchmarks/run_queue.sh: the queue that keeps learning runs bounded and resumable."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

RUN_QUEUE = Path(__file__).resolve().parents[2] / "benchmarks" / "run_queue.sh"

pytestmark = pytest.mark.skipif(shutil.which("flock") is None, reason="needs flock (util-linux)")

# Stands in for the interpreter: records the arguments it got and sleeps when asked to,
# so the test sees what the queue would have handed to recipes/train.py.
FAKE_PYTHON = """#!{python}
import sys, time
args = sys.argv[1:]
print("ARGS", " ".join(args), flush=True)
for arg in args:
    if arg.startswith("sleep="):
        time.sleep(float(arg.split("=")[1]))
"""


def run_queue(tmp_path, lines):
    fake = tmp_path / "python"
    fake.write_text(FAKE_PYTHON.format(python=sys.executable))
    fake.chmod(0o755)
    queue = tmp_path / "jobs.txt"
    queue.write_text("\n".join(lines) + "\n")
    env = {**os.environ, "PYTHON": str(fake), "RUN_QUEUE_LOGS": str(tmp_path / "logs")}
    subprocess.run(["bash", str(RUN_QUEUE), str(queue)], env=env, check=True, timeout=60)
    return queue


def test_jobs_run_in_order_with_resume_and_leave_the_queue(tmp_path):
    queue = run_queue(
        tmp_path,
        ["# a comment stays", "60 first task=FetchReach seed=0", "", "60 second task=FetchPush seed=1"],
    )
    assert queue.read_text().split("\n")[0] == "# a comment stays"
    assert "task=" not in queue.read_text()
    first = (tmp_path / "logs" / "first.log").read_text()
    assert first.strip() == "ARGS recipes/train.py task=FetchReach seed=0 progress=false resume=auto"
    assert "task=FetchPush seed=1" in (tmp_path / "logs" / "second.log").read_text()
    done = (tmp_path / "jobs.txt.done").read_text().splitlines()
    assert [line.split(" ", 1)[1] for line in done] == [
        "start 60 first task=FetchReach seed=0",
        "end rc=0 first",
        "start 60 second task=FetchPush seed=1",
        "end rc=0 second",
    ]


def test_a_job_past_its_limit_is_stopped_and_the_next_one_runs(tmp_path):
    run_queue(tmp_path, ["1 slow sleep=30", "60 quick seed=2"])
    done = (tmp_path / "jobs.txt.done").read_text()
    assert "end rc=124 slow" in done
    assert "end rc=0 quick" in done


def test_a_script_line_runs_that_script_with_its_own_arguments(tmp_path):
    run_queue(tmp_path, ["60 retest recipes/retest.py runs/x --rollouts 100", "60 train seed=3"])
    assert (tmp_path / "logs" / "retest.log").read_text().strip() == "ARGS recipes/retest.py runs/x --rollouts 100"
    assert (
        tmp_path / "logs" / "train.log"
    ).read_text().strip() == "ARGS recipes/train.py seed=3 progress=false resume=auto"
