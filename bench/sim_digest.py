"""Fingerprints of simulated results, to prove a speed-up changed nothing that is simulated.

A performance change to the virtual BS2 or the simulated robot must keep every trajectory,
summary, DEBUG byte and device event bit for bit. This script runs a fixed set of closed-loop
missions (the generated firmware on the bundled worlds and the benchmark's tours, the golden
corpus's Boe-Bot programs, with and without noise, lag and trims) and every golden-corpus image
on the bare VM with a device that records each pin event, and prints one SHA-256 per case over
the exact `repr` of everything produced (floats in full precision).

    python bench/sim_digest.py --save /tmp/before.json     # on the old code
    python bench/sim_digest.py --compare /tmp/before.json  # on the new code: exit 1 on change
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_sim import TOUR, WALLED_TOUR  # noqa: E402

from stampgen.sim.firmware import build_firmware  # noqa: E402
from stampgen.sim.loop import SimResult, run_image  # noqa: E402
from stampgen.sim.robot import RobotParams  # noqa: E402
from stampgen.sim.world import World, load_world  # noqa: E402
from stampgen.vm.devices import EventLog  # noqa: E402
from stampgen.vm.machine import Machine, VMError  # noqa: E402

CORPUS = ROOT.parent / "shared" / "corpus"
WORLDS = ("square", "square_obstacle", "waypoints_box")
#: robot variants: the default, a slow lag with trims, and every kind of noise (seeded)
PARAMS = {
    "default": RobotParams(),
    "lag-trim": RobotParams(tau_s=0.15, trim_left=3.0, trim_right=-2.0),
    "noisy": RobotParams(seed=7, speed_spread=0.05, ir_miss=0.1, ir_false=0.05,
                         heading_walk_deg=0.5),
}


def _result_text(r: SimResult) -> str:
    """Everything a closed-loop run produced, as exact text."""
    return repr((
        r.samples, r.summary, r.debug, bytes(r.serial.bytes), r.serial.times_us, r.tones,
        r.reason, r.virtual_s, r.statements,
        (r.bot.x, r.bot.y, r.bot.theta, r.bot.v_left, r.bot.v_right, r.bot.t_us),
    ))


class _Recorder(EventLog):
    """Every device event, in the order the machine delivered it, and an input pattern."""

    def sample(self, t_us: float, pin: int) -> int | None:
        self.events.append(("sample", t_us, pin))
        return (int(t_us) // 1000 + pin) & 1  # some pattern the program can react to

    def finish(self, t_us: float) -> None:
        self.events.append(("finish", t_us))


def _corpus_images() -> Iterator[tuple[str, bytes]]:
    for path in sorted(CORPUS.glob("*.json")):
        data = json.loads(path.read_text())
        if data.get("ok") and data.get("eeprom"):
            yield path.stem, bytes.fromhex(data["eeprom"])


def cases() -> Iterator[tuple[str, str]]:
    """(name, exact text) of every case."""
    missions: list[tuple[str, World, str | None, int]] = [
        (w, load_world(w), None, tel) for w in WORLDS for tel in (0, 5)
    ]
    missions += [("tour", TOUR, None, 0), ("walled tour", WALLED_TOUR, None, 0),
                 ("walled tour, follow", WALLED_TOUR, "path_following", 0)]
    for name, world, template, telemetry in missions:
        image = build_firmware(1.0, 10.0, world, template=template, telemetry=telemetry).image
        for pname, params in PARAMS.items():
            r = run_image(image, world, max_time_s=60.0, params=params)
            yield f"{name} tel={telemetry} {pname}", _result_text(r)
        r = run_image(image, world, max_time_s=20.0, stop_at_rest=False)
        yield f"{name} tel={telemetry} no-rest", _result_text(r)
    corpus = dict(_corpus_images())
    for stem in sorted(s for s in corpus if s.startswith("boebot_")):
        for w in WORLDS:
            for pname, params in PARAMS.items():
                r = run_image(corpus[stem], load_world(w), max_time_s=20.0, params=params)
                yield f"{stem} in {w} {pname}", _result_text(r)
    for stem, image in corpus.items():
        m = Machine(image)
        rec = m.attach(_Recorder())
        m.feed_input(b"12 ab\r", t_us=5000)
        m.close_input()
        try:
            reason = m.run(until_us=3_000_000)
            state = (reason, m.time_us, m.statements, m.ram, m.debug_output)
        except VMError as exc:
            state = ("vmerror", str(exc))
        yield f"vm {stem}", repr((state, rec.events))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--save", type=Path, help="write the digests to this JSON file")
    group.add_argument("--compare", type=Path, help="compare with digests saved earlier")
    args = ap.parse_args()
    digests = {name: hashlib.sha256(text.encode()).hexdigest() for name, text in cases()}
    if args.save:
        args.save.write_text(json.dumps(digests, indent=1) + "\n")
        print(f"{len(digests)} digests written to {args.save}")
        return 0
    if args.compare:
        before = json.loads(args.compare.read_text())
        changed = [n for n in sorted(set(before) | set(digests)) if before.get(n) != digests.get(n)]
        for name in changed:
            print(f"CHANGED: {name}")
        print(f"{len(digests) - len(changed)} of {len(digests)} cases identical")
        return 1 if changed else 0
    for name, digest in digests.items():
        print(f"{digest[:16]}  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
