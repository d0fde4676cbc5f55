"""The simulated Boe-Bot world: the exact firmware image on the virtual BS2, in closed loop.

* `robot.BoeBot` — servos (P13 left, P12 right), IR pairs (P8/P9, P2/P0), whiskers (P5, P7)
  and piezo (P4) as a `stampgen.vm.devices.Device`, moving by exact unicycle integration
  between the virtual BS2's pin events;
* `world` — worlds in TOML/JSON (bounds, circles, rectangles, polygons, start, target or
  waypoints), validated; bundled ones in `worlds/` (`square`, `square_obstacle`, ...);
* `loop.run_image` — image + world → trajectory and `metrics.Summary` (reached, time_s,
  final_error_cm, min_clearance_cm, collisions); `loop.measure_loop_period`;
* `sweep` — the design package's host float model over a (k1, k2) grid at once;
* `telemetry` — DEBUG telemetry lines → CSV rows (shared with `stampgen monitor --csv`);
* `plot`, `figures` — pictures of runs and sweeps, the paper's figures 6-8;
* `commands` — the logic of `stampgen simulate` and `stampgen sweep`.
"""
