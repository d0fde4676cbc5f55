"""Flash a full 2 KB image (128 packets) to the paced virtual Stamp; compare with the wire limit.

Wire limit (protocol.md 6): per packet 18 bytes out (the echo arrives while they are sent),
the modelled EEPROM write (5 ms) and the 1-byte ACK, each byte 10 bits at 9600 baud:
    128 * (19 * 10 / 9600 + 0.005) s = 3.173 s.
Goal: download time <= 1.1 x that (no fixed sleeps per packet).  Run:  python bench/bench_flash.py
Options: --runs N (default 3), --no-pty, --no-rfc2217.
"""

from __future__ import annotations

import argparse
import os
import queue
import random
import statistics
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from stampgen.bridge import session
from stampgen.bridge.image import load
from stampgen.bridge.transport import SerialLink
from stampgen.bridge.virtual import EEPROM_WRITE_S

WIRE_LIMIT_S = 128 * (19 * 10 / 9600 + EEPROM_WRITE_S)
CLI = [sys.executable, "-c", "from stampgen.cli import main; main()"]


def one_flash(port: str, image_path: Path) -> tuple[float, float]:
    """(download seconds, whole session seconds) of one flash."""
    image = load(image_path)
    # A freshly started server on a loaded machine can be slow to answer its first ID bytes;
    # identification is not what is measured here, so it gets a patient timeout.
    timeouts = session.Timeouts(id_s=1.0, attempts=5)
    with SerialLink(port) as link:
        result = session.flash_on(link, image, timeouts=timeouts)
    assert len(result.image.packets) == 128
    return result.download_seconds, result.seconds


def served(args: list[str]) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(
        [*CLI, "virtual-stamp", *args], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL
    )
    assert proc.stdout is not None
    lines: queue.Queue[bytes] = queue.Queue()
    threading.Thread(target=lambda: lines.put(proc.stdout.readline()), daemon=True).start()
    try:
        return proc, lines.get(timeout=20).decode().strip()
    except queue.Empty:
        proc.kill()
        raise SystemExit("virtual-stamp did not start") from None


def report(name: str, runs: list[tuple[float, float]]) -> None:
    download = statistics.median(r[0] for r in runs)
    whole = statistics.median(r[1] for r in runs)
    print(
        f"{name:<22} download median {download:6.3f} s  ratio {download / WIRE_LIMIT_S:5.3f}x"
        f"   whole session (reset+ID+download+sign-off) {whole:6.3f} s"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--no-pty", action="store_true")
    parser.add_argument("--no-rfc2217", action="store_true")
    opts = parser.parse_args()
    rng = random.Random(2048)
    with tempfile.TemporaryDirectory() as tmp:
        image_path = Path(tmp) / "full.bin"
        image_path.write_bytes(bytes(rng.randrange(256) for _ in range(2048)))
        print(f"wire limit for 128 packets at 9600 8N1 + 5 ms EEPROM write: {WIRE_LIMIT_S:.3f} s")
        report(
            "bs2sim:// in process", [one_flash("bs2sim://", image_path) for _ in range(opts.runs)]
        )
        if os.name == "posix" and not opts.no_pty:
            proc, port = served(["--pty"])
            try:
                report("pty subprocess", [one_flash(port, image_path) for _ in range(opts.runs)])
            finally:
                proc.terminate()
                proc.wait(5)
        if not opts.no_rfc2217:
            proc, url = served(["--rfc2217", "0"])
            try:  # the URL is printed once the server listens: no need to wait
                report("rfc2217 loopback", [one_flash(url, image_path) for _ in range(opts.runs)])
            finally:
                proc.terminate()
                proc.wait(5)
        print(f"goal: ratio <= 1.10 (download phase); {WIRE_LIMIT_S * 1.1:.3f} s")


if __name__ == "__main__":
    main()
