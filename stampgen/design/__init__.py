"""Controller design for the Boe-Bot and `stampgen build`.

* robot.py      - the Boe-Bot model (wheels, servo curves) and calibration files
* control.py    - eq. (4)/(5), wheel speeds and saturation, vectorised (numpy)
* reference.py  - the host float closed loop, many (k1, k2, start) runs at once, optionally
                  with IR headlights and eq. (5) around obstacles
* fixedpoint.py - */ 8.8, ** 0.16 and brads, with their quantization errors
* timing.py     - eq. (3) and the per-statement execution-time model (T_exe)
* vmtiming.py   - T_exe measured by running a built program on the virtual BS2
* tables.py     - speed -> PULSOUT width, distance -> pulses, angle -> pulses
* telemetry.py  - the firmware's DEBUG telemetry line, documented, with a decoder
* render.py     - finding and rendering the Jinja2 templates (templates/*.bs2.j2)
* inputs.py     - reading calibration and waypoint files, with one-line errors
* plan.py       - the build pipeline: numbers -> PBASIC -> tokenized, checked, recorded
* cli.py        - what `stampgen build` does once click has parsed the options
"""
