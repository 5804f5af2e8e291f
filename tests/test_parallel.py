"""spawn_map: results in task order or as they complete; dead workers stop the job."""

import operator
import subprocess
import sys
import textwrap

from cass.parallel import spawn_map


def test_results_ordered_and_unordered():
    tasks = list(range(-5, 6))
    assert list(spawn_map(operator.neg, tasks, 2)) == [-t for t in tasks]
    assert sorted(spawn_map(abs, tasks, 2, ordered=False)) == sorted(abs(t) for t in tasks)


def test_script_without_main_guard_stops_with_one_clear_line(tmp_path):
    # every spawned worker re-imports this script and would start the job again
    script = tmp_path / "job.py"
    script.write_text(
        textwrap.dedent(
            """
            import operator
            from cass.parallel import spawn_map
            print(list(spawn_map(operator.neg, range(8), 2)))
            """
        )
    )
    run = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert run.returncode != 0
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith("cass.errors.WorkerError: worker processes stopped")
    assert 'if __name__ == "__main__":' in last
    assert "[0, -1" not in run.stdout  # the job did not run


def test_script_with_main_guard_runs(tmp_path):
    script = tmp_path / "job.py"
    script.write_text(
        "import operator\nfrom cass.parallel import spawn_map\n\n"
        'if __name__ == "__main__":\n'
        "    print(list(spawn_map(operator.neg, range(4), 2)))\n"
    )
    run = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[0, -1, -2, -3]"
