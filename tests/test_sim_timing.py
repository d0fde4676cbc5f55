"""T_exe closed with build: the predicted and the emulated servo-loop period agree (issue 6).

`stampgen build` (timing "vm", the default) first predicts each pass of the servo loop with
its statement model, then measures the passes on the virtual BS2 and designs with those. Here
the emulated period in the record is checked against an independent closed-loop run of the
same image with the simulated robot, and the prediction against the emulation (within 2 %).
"""

from __future__ import annotations

import pytest

from stampgen.sim.firmware import build_firmware
from stampgen.sim.loop import measure_loop_period
from stampgen.sim.world import load_world


@pytest.mark.parametrize("template", ["path_following", "obstacle_avoidance"])
def test_record_has_predicted_and_emulated_period(template: str) -> None:
    w = load_world("square")  # nothing in sight: the IR template runs its goal-seeking passes
    fw = build_firmware(1.0, 10.0, w, template=template)
    assert fw.record is not None
    timing = fw.record["timing"]
    both = timing["predicted_vs_emulated"]
    assert both["agree_within_2_percent"] is True
    predicted, emulated = both["predicted_control_period_ms"], both["emulated_control_period_ms"]
    assert abs(predicted - emulated) <= 0.02 * emulated
    # the firmware is designed with the emulated period ...
    assert timing["control_period_ms"] == pytest.approx(emulated)
    # ... which is what the virtual BS2 shows in closed loop with the robot (one control
    # period = pass A + pass B = two left-servo pulse gaps; an even count of gaps averages them)
    period = measure_loop_period(fw.image, w, skip_s=2.5, measure_s=1.0)
    assert 2 * period.mean_ms == pytest.approx(emulated, rel=0.005)
