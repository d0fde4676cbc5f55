"""Controller design for the Boe-Bot: robot model, control laws, reference model, fixed point,
timing (eq. 3), lookup tables, template rendering and `stampgen build`.

Pure numpy functions live in robot.py, control.py, reference.py; everything the firmware needs
is computed in plan.py and rendered by render.py.
"""
