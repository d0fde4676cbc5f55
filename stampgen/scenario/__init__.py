"""Scenario tests: one BS2 program driven through steps in virtual time (`stampgen test`).

A scenario is a TOML file. Paths are relative to the scenario file; times are virtual seconds
(the program runs on the virtual BS2's clock, so a 10-minute scenario takes seconds).

    name = "hello"                   # optional: the JUnit test name (default: the file name)
    program = "hello.bs2"            # required: PBASIC source, 2048-byte image or corpus JSON
    timeout = 5.0                    # default virtual seconds each waiting step may take
    fail_debug = ["Error"]           # optional: text that fails the scenario whenever it
                                     # appears in the DEBUG output (a string or a list)
    world = "square"                 # optional: pins wired to a simulated Boe-Bot in this world
                                     # (a world file or a bundled world: see
                                     # `stampgen simulate --help-world`)
    robot = "ideal"                  # with world: "ideal", "noisy" (seeded imperfections, as
                                     # `simulate --noise`) or a calibration file

    [[step]]
    wait_debug = "Ready"             # DEBUG output since the last match contains this text
    [[step]]
    send = "42\\r"                    # bytes for DEBUGIN (SERIN 16)
    [[step]]
    set_pin = { pin = 5, level = 0 } # drive input P5 low (a whisker pressed); stays until
                                     # changed; level = -1 lets go of the pin again
    [[step]]
    wait = 0.5                       # let virtual time pass
    [[step]]
    expect_pin = { pin = 10, level = 1 }   # P10 is at this level now (output latch, or the
                                           # level an input reads)
    [[step]]
    expect_pulse = { pin = 13, min_us = 1600, max_us = 1800 }
                                     # the next PULSOUT on P13 comes within the timeout and
                                     # is this wide (µs)
    [[step]]
    expect_reached = { within_cm = 3 }     # with a world: the robot gets within this distance
                                           # of the target before the timeout (default: the
                                           # world's tolerance)
    [[step]]
    fail_debug = "Overflow"          # from this step on, this text fails the scenario

Each [[step]] has exactly one of the keys above, and may have `timeout` (virtual seconds) to
override the default for that step. Steps are numbered from 1 in reports. Texts may use the
escapes \\r \\n \\t \\\\ and \\xNN (also in TOML 'literal strings'); a text is bytes 0..255.
A waiting step (wait_debug, expect_pulse) ends at the time stamp of the DEBUG byte or pulse
that satisfied it (expect_reached: within 10 ms of the robot getting there); the program
itself may then be up to 1 ms ahead (plus the rest of a long instruction such as PAUSE), so a
pin checked right after a DEBUG may not show what the next instruction does: `wait` a little.

The scenario fails at its first failing step, or when the program crashes (a program that
ends with END or STOP only fails a step that still waits for it). `stampgen test` exits 0
when every scenario passed, 1 when any failed (one line per failure: the step, what was
expected, what was seen and the virtual time) and 2 when a scenario file is invalid
(FILE:LINE: key: problem).
"""
