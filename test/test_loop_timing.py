"""The free-run part of a recorded loop's timing: commands counted and timed from their frame."""
from ellipsoid_tools.run_measurements import _free_run_commands, LoopTiming
import pytest


def test_a_free_run_counts_commands_per_frame_and_times_each_from_its_frame():
    clouds = {0.0: 0, 0.05: 50_000_000, 0.1: 100_000_000, 0.15: 150_000_000}
    commands = {0.0: 10_000_000, 0.05: 130_000_000, 0.15: 160_000_000}   # none for 0.1
    timing = LoopTiming(3, [], 20.0, lockstep=False)
    _free_run_commands(timing, clouds, commands, [0.05, 0.1, 0.15])
    assert timing.commands == 2                        # the held t = 0 frame left out
    assert timing.command_ms == pytest.approx([80.0, 10.0])
    text = timing.summary()
    assert 'free run: 3 of 3 clouds answered, 2 commands (0.67 per frame' in text
    assert 'frame -> /cmd_force of its tick median 45.0 p95 76.5 max 80.0 ms' in text
