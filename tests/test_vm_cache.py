"""The compiled-code cache is an object the caller holds: fresh = cold, shared = warm, bounded,
and safe to share between threads (stampgen.vm.cache)."""

from __future__ import annotations

import threading

import pytest

from stampgen.pbasic import tokenize
from stampgen.vm import Machine, StopReason
from stampgen.vm.cache import DEFAULT_CACHE, CodeCache
from stampgen.vm.codegen import BlockCompiler

HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"
# 3 blocks at least: the loop, the subroutine, the final DEBUG (sum of 1..100 = 5050)
PROGRAM = HEAD + """
i VAR Byte
s VAR Word
FOR i = 1 TO 100
  GOSUB Add
NEXT
DEBUG DEC s, CR
END
Add:
  s = s + i
  RETURN
"""


def _image(n: int = 100) -> bytes:
    return tokenize(PROGRAM.replace("100", str(n))).eeprom


@pytest.fixture
def compiles(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The addresses of every block really compiled (not taken from a cache)."""
    seen: list[int] = []
    real = BlockCompiler.compile_block

    def counting(self: BlockCompiler, stream: object, addr: int, slots: list[int]) -> object:
        seen.append(addr)
        return real(self, stream, addr, slots)  # type: ignore[arg-type]

    monkeypatch.setattr(BlockCompiler, "compile_block", counting)
    return seen


def _run(image: bytes, cache: CodeCache | None) -> tuple[bytes, int, int]:
    m = Machine(image, cache=cache)
    assert m.run(until_us=10_000_000) is StopReason.END
    return m.debug_output, m.statements, m.time_us


def test_a_fresh_cache_compiles_and_a_shared_one_binds(compiles: list[int]) -> None:
    image = _image()
    cache = CodeCache()
    first = _run(image, cache)
    cold = len(compiles)
    assert first[0] == b"5050\r" and cold >= 2 and len(cache) == 1
    assert _run(image, cache) == first and len(compiles) == cold  # warm: nothing compiled
    assert _run(image, CodeCache()) == first and len(compiles) == 2 * cold  # cold again


def test_machines_without_a_cache_share_the_process_wide_one(compiles: list[int]) -> None:
    image = _image(77)  # an image no other test runs
    DEFAULT_CACHE.clear()
    _run(image, None)
    cold = len(compiles)
    assert cold > 0 and len(DEFAULT_CACHE) == 1
    _run(image, None)
    assert len(compiles) == cold
    assert Machine(image).cache is DEFAULT_CACHE


def test_the_cache_keeps_the_most_recently_used_images(compiles: list[int]) -> None:
    cache = CodeCache(images=2)
    a, b, c = _image(10), _image(20), _image(30)
    for image in (a, b, a, c):  # c evicts b, the least recently used
        _run(image, cache)
    assert len(cache) == 2
    before = len(compiles)
    _run(a, cache)
    assert len(compiles) == before  # a stayed
    _run(b, cache)
    assert len(compiles) > before  # b was dropped


def test_threads_sharing_a_cache_get_the_single_threaded_results() -> None:
    images = [_image(n) for n in (11, 12, 13, 14)]
    expected = [_run(im, CodeCache()) for im in images]
    cache = CodeCache(images=2)  # smaller than the images in use: evictions while running
    results: dict[tuple[int, int], tuple] = {}
    errors: list[BaseException] = []

    def worker(k: int) -> None:
        try:
            for r in range(5):
                i = (k + r) % len(images)
                results[(k, r)] = (i, _run(images[i], cache))
        except BaseException as exc:  # noqa: BLE001 - reported by the main thread
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=120)
    assert not errors and len(results) == 20
    assert all(res == expected[i] for i, res in results.values())


def test_a_cache_holds_at_least_one_image() -> None:
    with pytest.raises(ValueError, match="images = 0"):
        CodeCache(images=0)
