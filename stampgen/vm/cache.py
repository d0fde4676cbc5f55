"""Compiled block code shared between machines that run the same image.

A sweep, a population of robots or a test suite runs one image many times; compiling its blocks
once and binding the code to each new Machine saves most of the start-up. The cache is an object
the caller can hold: `Machine(image, cache=CodeCache())` starts cold and shares with nobody;
without one a machine uses `DEFAULT_CACHE`, bounded and process-wide. A benchmark that wants
"compile included" figures gives each run a fresh cache (or calls `DEFAULT_CACHE.clear()`).

Every method takes the cache's lock, so machines in several threads may share one.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from types import CodeType

from stampgen.vm.decode import DecodeError, Stream, reachable

#: images the process-wide cache keeps (the least recently used are dropped)
DEFAULT_IMAGES = 32


class CodeCache:
    """Per image (its 2048 bytes): its bit stream, GOSUB return slots, lowest code byte and
    the compiled code of each block by bit address; at most `images` images, LRU."""

    def __init__(self, images: int = DEFAULT_IMAGES) -> None:
        if images < 1:
            raise ValueError(f"images = {images}: a code cache holds at least 1 image")
        self.images = images
        self._entries: OrderedDict[bytes, dict] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        with self._lock:
            return len(self._entries)

    def clear(self) -> None:
        """Forget every image (the next machines compile from scratch)."""
        with self._lock:
            self._entries.clear()

    def _entry(self, image: bytes) -> dict:
        """The entry of one image, made most recently used; call with the lock held."""
        entry = self._entries.get(image)
        if entry is None:
            entry = self._entries[image] = {}
            while len(self._entries) > self.images:
                self._entries.popitem(last=False)
        else:
            self._entries.move_to_end(image)
        return entry

    def stream(self, image: bytes) -> Stream:
        """The (immutable) bit stream of an image."""
        with self._lock:
            entry = self._entry(image)
            stream = entry.get("stream")
            if stream is None:
                stream = entry["stream"] = Stream(image)
            return stream

    def slots(self, image: bytes, stream: Stream) -> list[int]:
        """The 256 GOSUB return slot addresses of an image (a copy)."""
        with self._lock:
            entry = self._entry(image)
            slots = entry.get("slots")
            if slots is None:
                slots = entry["slots"] = stream.addresses(0, 256)
            return list(slots)

    def program_low(self, image: bytes, start: int) -> int:
        """Lowest EEPROM byte of the code reachable in the image as loaded."""
        with self._lock:
            low = self._entry(image).get("low")
        if low is None:  # decoded outside the lock: two threads may both do it, same result
            try:
                last = max(ins.end for ins in reachable(image).values())
            except DecodeError:
                last = start
            low = 2047 - (last - 1) // 8
            with self._lock:
                self._entry(image)["low"] = low
        return low

    def block(self, image: bytes, pc: int) -> tuple[CodeType, int] | None:
        """(module code, lowest EEPROM byte read) of the block at `pc`, if compiled before."""
        with self._lock:
            return self._entry(image).get(pc)

    def put_block(self, image: bytes, pc: int, code: CodeType, low_byte: int) -> None:
        """Keep a block compiled for `image` for the machines that run it next."""
        with self._lock:
            self._entry(image)[pc] = (code, low_byte)


#: the cache of machines not given one
DEFAULT_CACHE = CodeCache()

__all__ = ["DEFAULT_CACHE", "DEFAULT_IMAGES", "CodeCache"]
