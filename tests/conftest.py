"""Test-suite wide settings: the ``slow`` marker and the hypothesis profile.

``make test`` runs everything; ``make test-fast`` skips what is marked slow (browser
tests, whole-process CLI runs, full automatic tests on the twin) for a quick inner loop.
Slow tests are marked here by file or by name, so a test module need not know.
"""

import os

import pytest
from hypothesis import settings

# property-based tests: random examples locally (they hunt for new bugs), a fixed
# sequence in CI (a landing must not depend on the luck of the draw)
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

SLOW_FILES = (
    "tests/ui/",  # a real browser, a real server
    "tests/cli/test_runtime.py",  # whole processes, recordings, SIGKILL
    "tests/cli/test_noise_plan.py",  # three whole Table 2.3 runs through the CLI
    "tests/runtime/test_interrupted_modes.py",
    "tests/test_envelope_and_gains.py",
    "tests/ema/test_validation_subset.py",
    "tests/runtime/test_recorder.py",
    "tests/rig/daqmx/test_table_2_3.py",  # three whole Table 2.3 runs
)
SLOW_TESTS = (
    "test_ema_run_finds_every_mode",
    "test_ema_run_over_a_range_without_modes_says_so",
    "test_bad_input_exit_2_without_traceback",
    "test_bad_config_names_file_and_field",
    "test_tune_cli_writes_tables_figures_schedule_and_modal_run_uses_it",
    "test_table_2_3_plan_on_a_noisy_lvdt_with_default_settings",
    "test_published_uff_from_another_system_free_free_beam",  # a 1000-point hammer set
    "test_the_estop_counts_as_latched_while_the_test_cannot_move",  # two EMAs on the twin
    "test_a_trip_in_the_dwells_keeps_the_identification",  # two EMAs with dwells
)


def pytest_collection_modifyitems(config, items):
    for item in items:
        path = item.nodeid.split("::")[0]
        if path.startswith(SLOW_FILES) or item.name.split("[")[0] in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)


def default_sigint() -> None:
    """``preexec_fn`` for a child the test will Ctrl-C: a shell's background job (a CI
    script run with ``&``) starts with SIGINT ignored, and a child inherits that, so
    Python would install no KeyboardInterrupt handler and the signal would be lost."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)
