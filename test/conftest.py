"""Shared fixtures: an isolated DDS environment per ROS test, the venv's executables, and a headless
rerun viewer."""

import socket
import subprocess
import sys
from pathlib import Path

import pytest
from ros_helpers import isolated_env

VENV_BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parent.parent


@pytest.fixture
def ros_env(tmp_path):
    """Environment for ROS subprocesses (ros_helpers.isolated_env: own ROS_DOMAIN_ID, discovery on
    localhost only), with the per-user data directory (node outputs with no path given) inside
    the test's tmp_path."""
    return {**isolated_env(), "FLEXROBOT_DATA_DIR": str(tmp_path / "data")}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def headless_viewer(tmp_path):
    """A rerun gRPC server that saves what it receives (no window): `rerun --port P --save FILE`."""
    from flexrobot_sim.review.sinks import rerun_executable  # why: rerun (~1 s) only for the viewer tests

    port, path = _free_port(), tmp_path / "received.rrd"
    proc = subprocess.Popen([rerun_executable(), "--port", str(port), "--save", str(path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        yield f"127.0.0.1:{port}", path
    finally:
        proc.terminate()
        proc.wait(timeout=10)


# Test files whose tests take more than a few seconds each (simulations of whole load cases,
# studies, CLI subprocesses that load the numba kernels, the rerun viewer, a colcon build): every
# test in them is marked `slow`. A single long test elsewhere carries @pytest.mark.slow itself.
SLOW_FILES = {
    "test_cli_hardening.py", "test_cli_properties.py", "test_colcon_workspace.py", "test_fatigue_cli.py",
    "test_kernels_compile.py", "test_physical_checks.py", "test_recursive_dynamics.py", "test_review.py",
    "test_review_live_hooks.py", "test_sim_cli.py", "test_sim_energy.py", "test_sim_rigid.py",
    "test_sim_rotating.py", "test_sim_static.py", "test_study_cli.py", "test_study_real.py",
    "test_study_runner.py", "test_optimize.py", "test_cli.py",
}
# Single long tests in otherwise quick files (measured with --durations; each > ~5 s on a loaded
# 2-core machine): "file::test" (every parametrisation).
SLOW_TESTS = {
    "test_periodic.py::test_thinnest_default_design_lives_the_same_from_1_2_and_5_cycles",
    "test_periodic.py::test_stresses_beyond_R_e_and_R_m_are_reported",
    "test_periodic.py::test_two_level_block_gives_the_closed_form_damage_per_block",
    "test_periodic.py::test_run_mcap_is_periodic_by_default_and_whole_history_on_request",
    "test_periodic.py::test_json_into_a_closed_pipe_or_a_full_disk",
    "test_periodic.py::test_stresses_near_the_float_limit_stay_valid_json",
    "test_periodic.py::test_csv_of_one_or_two_rows_is_an_error",
    "test_criteria.py::test_study_objectives_choose_the_pareto_columns",
    "test_time_optimal.py::test_study_plans_the_reference_trajectory_once_and_resume_reuses_it",
    "test_duty_cycle.py::test_bad_cases_on_the_command_line_are_one_line_exit_2",
    "test_markers.py::test_recording_with_markers_decodes_with_both_readers",
    "test_accumulator.py::test_any_split_equals_batch",
    "test_trajectory_file.py::test_trajectory_cli_output_is_a_file_load_case",
}


# Fixtures that put a test on a ROS graph (ros_env: its DDS domain; live_run: a whole live run),
# and fixtures that make a test long (run_mcap: a `flexrobot simulate -o` subprocess).
ROS_FIXTURES = {"ros_env", "live_run"}
SLOW_FIXTURES = {"run_mcap"}


def pytest_collection_modifyitems(items):
    """Every test on a ROS graph (it uses a ROS_FIXTURES fixture, directly or through another
    fixture) is marked `ros`; every test of SLOW_FILES, of SLOW_TESTS or with a SLOW_FIXTURES
    fixture `slow`: `make test-fast` leaves both out, `make test` runs them."""
    for item in items:
        used = set(getattr(item, "fixturenames", ()))
        if used & ROS_FIXTURES:
            item.add_marker(pytest.mark.ros)
        if item.path.name in SLOW_FILES or used & SLOW_FIXTURES or \
                f"{item.path.name}::{item.originalname}" in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)
