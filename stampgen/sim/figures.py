"""The paper's figures 6-8, reproduced by the generated firmware on the virtual BS2.

    python -m stampgen.sim.figures [DIR]        (default DIR: docs)

writes DIR/figure6.png (k1 = 1, k2 = 10), DIR/figure7.png (k1 = 10, k2 = 0) and
DIR/figure8.png (obstacle avoidance, f_r = 100 cm, d = 5 cm), each with the host float model's
path drawn on top, and prints one summary line per figure. The runs are deterministic, so the
pictures only change when the firmware, the VM or the robot model does.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from stampgen.design.robot import DEFAULT_ROBOT
from stampgen.errors import StampgenError
from stampgen.sim.commands import plot_run, report
from stampgen.sim.firmware import build_firmware
from stampgen.sim.loop import run_image
from stampgen.sim.robot import RobotParams
from stampgen.sim.world import load_world


@dataclass(frozen=True)
class Figure:
    name: str
    k1: float
    k2: float
    world: str
    title: str


FIGURES = (
    Figure("figure6", 1.0, 10.0, "square", "Fig. 6: path following, k1 = 1, k2 = 10"),
    Figure("figure7", 10.0, 0.0, "square", "Fig. 7: k1 = 10, k2 = 0 (bearing held: log spiral)"),
    Figure(
        "figure8",
        1.0,
        10.0,
        "square_obstacle",
        "Fig. 8: obstacle avoidance (eq. 5), k1 = 1, k2 = 10",
    ),
)


def make_figures(folder: str | Path) -> list[str]:
    """Build, run and draw the three figures into `folder`; one summary line per figure."""
    lines = []
    params = RobotParams()
    for fig in FIGURES:
        world = load_world(fig.world)
        fw = build_firmware(fig.k1, fig.k2, world)
        result = run_image(fw.image, world, max_time_s=60.0)
        out, host = report(fw, world, result, DEFAULT_ROBOT)
        path = Path(folder) / f"{fig.name}.png"
        plot_run(str(path), fw, world, result, host, params, title=fig.title)
        t = "-" if out["time_s"] is None else f"{out['time_s']:.2f} s"
        lines.append(
            f"{path}: reached {out['reached']} ({t}), final error {out['final_error_cm']:.1f} cm, "
            f"collisions {out['collisions']}, max distance to the float model "
            f"{out.get('host_max_deviation_cm', float('nan')):.1f} cm"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) > 1 or (args and args[0] in ("-h", "--help")):
        print(__doc__)
        return 0 if args and args[0] in ("-h", "--help") else 2
    try:
        for line in make_figures(args[0] if args else "docs"):
            print(line)
    except StampgenError as exc:
        from stampgen import cli_errors

        print(f"stampgen: error: {cli_errors.message(exc)}", file=sys.stderr)
        return cli_errors.exit_code(exc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
