"""The virtual clock's cost model: how long each BS2 instruction takes, in microseconds.

The BS2 fetches its tokens serially from the EEPROM, so an instruction costs a fixed part for its
opcode plus a part per expression item it reads (semantics.md §6.2 suggests a token-length model).
The numbers are fitted to the published measurements (semantics.md §6.1):

* `HIGH 1` / `LOW 1` 140 µs (EME): 100 + 1 item.
* `READ 0, x` 550 µs (Tracy Allen): 470 + 2 items.
* `WRITE` about 6 ms (Tracy Allen): 5920 + 2 items.
* `PULSOUT pin, const` 0.3 ms + 2 µs·d (RBB: two PULSOUTs cost 0.3 ms more than one): 220 + 2 items.
* `PAUSE n` 0.42 ms + n ms (M18: "almost 1 ms longer" for PAUSE + the next fetch): 380 + 1 item.
* `NEXT` with constant bounds and no STEP (5 items) 0.58 ms, so that
  `FOR ... PULSOUT 13,850 : PULSOUT 12,650 : PAUSE 20 : NEXT` takes exactly 24.6 ms (RBB p.89).
* `GOTO` 0.32 ms (EME measured 0.29 ms): the same servo body closed by DO...LOOP or GOTO then
  takes 24.34 ms, inside RBB's 24.6 ± 0.4 ms.
* Serial output adds 10 bit periods per byte (1.04 ms at 9600 baud) on top of the per-item cost.

Durations that an instruction's arguments select (PAUSE ms, PULSOUT 2 µs units, FREQOUT ms, NAP,
SLEEP, PWM cycles, serial bytes) are added by the executor at run time. The per-opcode numbers
are the `base_us` of each entry in stampgen.vm.instructions.
"""

from __future__ import annotations

from stampgen.vm.instructions import BS2, DEFAULT_US, InstructionSet

#: µs per expression item read from the EEPROM (pushed or inline)
ITEM_US = 40

#: fixed µs per opcode: each instruction's `base_us` in the instruction table (DEFAULT_US where
#: it gives none)
BASE_US: dict[int, int] = {op: spec.base_us for op, spec in BS2.items()}


def instruction_cost(op: int, nitems: int) -> int:
    """Fetch-and-dispatch time of one instruction, without its argument-selected duration."""
    return BASE_US.get(op, DEFAULT_US) + ITEM_US * nitems


def table_cost(table: InstructionSet, op: int, nitems: int) -> int:
    """`instruction_cost` in a variant's instruction table."""
    spec = table.get(op)
    return (DEFAULT_US if spec is None else spec.base_us) + ITEM_US * nitems


__all__ = ["BASE_US", "DEFAULT_US", "ITEM_US", "instruction_cost", "table_cost"]
