"""The example scripts run as a user runs them."""

import pathlib
import re
import subprocess
import sys

EXAMPLES = pathlib.Path(__file__).resolve().parent.parent / "examples"


def test_evaluate_policy_reports_both_evaluations_over_every_task():
    out = subprocess.run([sys.executable, str(EXAMPLES / "evaluate_policy.py"), "--num-envs", "4"],
                         check=True, capture_output=True, text=True).stdout
    rates = re.findall(r"success (\d+\.\d)% over 50 tasks", out)
    assert len(rates) == 2, out
    # Straight at the goal reaches the goals with no wall in between, and not the others.
    assert all(0.0 < float(rate) < 100.0 for rate in rates), out
