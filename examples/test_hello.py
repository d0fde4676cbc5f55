"""pytest tests for hello.bs2 with stampgen's plugin (fixture `bs2`): `python -m pytest examples`.

Set STAMPGEN_PROGRAM to test another build of the program (the CI example runs the broken
variant this way and expects it to fail).
"""

import os

PROGRAM = os.environ.get("STAMPGEN_PROGRAM", "hello.bs2")


def test_greets_and_doubles(bs2):
    bs2.load(PROGRAM)
    bs2.wait_debug("Ready\r", timeout=1)
    bs2.wait_debug("Number? ")
    bs2.send("21\r")
    assert bs2.wait_debug("\r") == "Twice that is 42\r"


def test_lights_p10_over_100(bs2):
    bs2.load(PROGRAM)
    bs2.wait_debug("Number? ")
    assert bs2.pin(10).level == 0
    bs2.send("60\r")
    bs2.wait_debug("Twice that is 120\r")
    bs2.run(0.01)  # the IF after the DEBUG runs a moment later
    assert bs2.pin(10).level == 1


def test_waits_for_input_in_virtual_time(bs2):
    bs2.load(PROGRAM)
    bs2.run(600)  # ten minutes with nobody typing: takes no time at all
    assert bs2.time >= 600 and bs2.text == "Ready\rNumber? "
