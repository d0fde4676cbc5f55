"""The virtual BASIC Stamp 2: runs tokenized EEPROM images with the BS2's semantics and timing.

API (stable; other parts of stampgen build on it):

* `Machine(eeprom, cache=None)`: a BS2 with one 2048-byte image (`cache`: a
  stampgen.vm.cache.CodeCache of compiled blocks, default the process-wide one);
  `.attach(device)`, `.run(until_us=...)` -> `StopReason` (END, STOP, TIME, INPUT, CRASH),
  `.ram` (32 bytes), `.words`, `.pins`, `.time_us`, `.statements`, `.debug_output`,
  `.feed_input(bytes)`, `.close_input()`, `.eeprom`, `.eeprom_writes`.
* `emulate(source_or_image, max_time=..., input=b"") -> EmulationResult` (`.debug` bytes, `.reason`,
  `.time_us`, `.statements`, `.machine`).
* `VMError`: a run that cannot go on (an undecodable instruction reached) raises it from `run` /
  `emulate` with `.address` (bit address), `.time_us`, `.statements` and `.debug` (the output
  until then). The VM runs every program the tokenizer accepts: it has no limit of its own on
  list lengths or expression sizes (the 2 KB image is the only one).
* `Device` (stampgen.vm.devices): what simulated hardware implements; DEBUG bytes reach devices as
  `serial(t, 16, byte, 9600)` events as they are sent.
* `disassemble(image)` (stampgen.vm.disasm): the decoded program with bit addresses.
* `Reference(image)` (stampgen.vm.reference): the slow step-by-step interpreter of a subset
  (`stampgen emulate --reference`), to check a surprising result of the compiled VM.
* The instruction table (stampgen.vm.instructions, `BS2`): each opcode's fields, stack layout,
  cost, emitter and listing format; docs/architecture.md says where to add an instruction.

Behaviour where no source fixes the firmware's (semantics.md §8, vectors/README.md "unknown"),
chosen here and tested in tests/test_vm_unknowns.py:

1. `/` by 0 gives $FFFF and `//` by 0 gives the dividend: what a shift-and-subtract divider yields.
2. SIN a = round(127·sin(2πa/256)) as a 16-bit two's-complement word, COS a = SIN(a+64); only the
   low 8 bits of the angle count. This reproduces the five documented points.
3. `x ATN y` = angle of the vector (x, y) in brads, round(atan2(y, x)·128/π) mod 256, with x and y
   read as two's complement (fits the forum claim 100 ATN 100 = 32, -100 ATN 100 = 96);
   `x HYP y` = truncated √(x²+y²) with signed x, y.
4. `<<` / `>>` by 16 or more give 0; DCD uses the low 4 bits (DCD 16 = 1); DIG d for d > 4 gives 0;
   REV 0 = 0 and REV n > 16 keeps reversing into a 16-bit result; ABS $8000 = $8000; NCD 0 = 0.
5. Comparisons give $FFFF for true, 0 for false.
6. GOSUB uses a 4-entry circular return stack: a 5th nested GOSUB overwrites the oldest entry, so
   the outermost RETURN "forgets its way back" (M22 p.210) and goes to a stale address. A RETURN
   with no GOSUB pending pops the entry below the pointer; never used, it holds ID 0, and return
   slot 0 is the start address: the program starts over with RAM kept (M22 p.210).
7. RANDOM: 16 steps of a 16-bit XNOR LFSR (taps 16, 14, 13, 11); 0 is an ordinary seed.
8. BUTTON: workspace 0 and pressed -> act and load `delay`; delay 0 acts on every pressed pass;
   delay 255 acts once per press; otherwise the workspace counts down each pressed pass and acts
   again, reloading `rate`, when it reaches 0; released clears it. Branch when act = targetstate.
9. Indexed variables wrap inside the 32-byte RAM (a byte index past B25 reaches INL...); stores
   into INS are lost. STR without a length reads at most 32 bytes, wrapping.
10. DEBUG of a value above 255 sends its low 8 bits; signed formatters send no space for values
    0..32767.
11. READ / WRITE locations use their low 11 bits (the 24LC16B ignores the rest).
12. FOR ... STEP 0 loops for ever (the range rule); NEXT follows tokens.md §8 exactly.
13. DEBUGIN / SERIN input is not echoed into debug_output (the Stamp's hardware echo on pin 16 is
    the serial bridge's business); a SERIN whose input runs out part-way leaves nothing changed
    and waits. Pin numbers above 15 in HIGH/LOW/... use their low 4 bits. In 7E1 baud modes a
    byte on the wire is its 8-bit frame (even parity in bit 7): SEROUT sends it so, SERIN jumps
    to its parity label on odd parity (without one it keeps the 7 data bits). Flow control
    (M18 p.317, "go" = 1 inverted, 0 true): SERIN holds fpin at go for the whole statement;
    SEROUT checks fpin once per bit time before each byte, its timeout counts from the start of
    the statement, and a wait that reaches the run's limit resumes with the next unsent byte.
    Open baud modes ($8000, SEROUT) leave the pin an input: only the active level is driven.
14. NAP and each 2.304 s period of SLEEP end with the watchdog's output glitch inside their
    documented length: for the last 18 ms every output pin is an input, then it is restored
    (level events both ways). END does not model its 2.3 s glitches: the machine halts and its
    clock stops there. XOUT assumes 60 Hz mains (11 cycles per code); PWM lasts 1.152 ms per
    cycle (EME-PWM).
15. A program that WRITEs over its own code and then reaches bits that no longer parse "will most
    likely crash" (M22 p.461): the machine halts with StopReason.CRASH and `crash_message` names
    the bit address. An image that is undecodable from the start raises VMError instead.
16. Timing (stampgen.vm.timing): an instruction's action happens after its fetch cost; an input
    read by an expression (`x = IN9` right after FREQOUT) is sampled at the end of that
    statement's fetch (180 µs for a LET of one pin).
17. A number formatter word whose low nibble is 15 selects base 16 - 15 = 1, which no formatter
    the tokenizer writes has (DEC 10, HEX 16, BIN 2; tokens.md §4.2): DEBUG/SEROUT and SERIN
    refuse it as undecodable (VMError naming the bit address when execution reaches it).
"""

from stampgen.vm.devices import Device
from stampgen.vm.emulate import EmulationResult, emulate
from stampgen.vm.machine import Machine, Pins, StopReason, VMError

__all__ = ["Device", "EmulationResult", "Machine", "Pins", "StopReason", "VMError", "emulate"]
