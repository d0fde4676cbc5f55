"""Numbers that describe the BS2 token format (tokens.md §2, §3, §4.2).

This module is the single source of these tables for the tokenizer *and* for anything that decodes
images (the VM, the disassembler), so the two can never disagree. Keep it stable: names and values
here are part of the package's interface.
"""

from __future__ import annotations

# ---- instruction opcodes: a 0 bit, then these 6 bits (tokens.md §3) ---------------------------
OP_END = 0x00
OP_SLEEP = 0x01
OP_NAP = 0x02
OP_STOP = 0x03
OP_OUTPUT = 0x04
OP_HIGH = 0x05
OP_TOGGLE = 0x06
OP_LOW = 0x07
OP_REVERSE = 0x08
OP_GOTO = 0x09
OP_GOSUB = 0x0A
OP_RETURN = 0x0B
OP_INPUT = 0x0C
OP_IF = 0x0D
OP_NEXT = 0x0E
OP_BRANCH = 0x0F
OP_LOOKUP = 0x10
OP_LOOKDOWN = 0x11
OP_RANDOM = 0x12
OP_READ = 0x13
OP_WRITE = 0x14
OP_PAUSE = 0x15
OP_FREQOUT1 = 0x16
OP_FREQOUT2 = 0x17
OP_DTMFOUT = 0x18
OP_XOUT = 0x19
OP_DONE = 0x1A
OP_SEROUT_NOFLOW = 0x20
OP_SEROUT_FLOW = 0x21
OP_SERIN_NOFLOW = 0x22
OP_SERIN_FLOW = 0x23
OP_PULSOUT = 0x24
OP_PULSIN = 0x25
OP_COUNT = 0x26
OP_SHIFTIN = 0x27
OP_SHIFTOUT = 0x28
OP_RCTIME = 0x29
OP_BUTTON = 0x2A
OP_PWM = 0x2B

#: opcode -> mnemonic, for disassemblers and error messages.
OPCODE_NAMES: dict[int, str] = {
    value: name[3:]
    for name, value in list(globals().items())
    if name.startswith("OP_") and isinstance(value, int)
}

# ---- expression operators: item codes 0..31 (tokens.md §2.4) ----------------------------------
SQR, ABS, NOT, NEG, DCD, NCD, COS, SIN = range(8)  # unary operators (0..7)
HYP, ATN, AND, OR, XOR, MIN, MAX, ADD, SUB = range(8, 17)
MULMID, MUL, MULHIGH, MOD, DIV, DIG, SHL, SHR, REV = range(17, 26)
GE, LE, EQ, NE, GT, LT = range(26, 32)  # comparisons give 0xFFFF / 0

#: operator code -> source spelling (NEG is a leading '-', NOT is '~').
OPERATOR_NAMES: dict[int, str] = {
    SQR: "SQR", ABS: "ABS", NOT: "~", NEG: "-", DCD: "DCD", NCD: "NCD", COS: "COS", SIN: "SIN",
    HYP: "HYP", ATN: "ATN", AND: "&", OR: "|", XOR: "^", MIN: "MIN", MAX: "MAX", ADD: "+",
    SUB: "-", MULMID: "*/", MUL: "*", MULHIGH: "**", MOD: "//", DIV: "/", DIG: "DIG",
    SHL: "<<", SHR: ">>", REV: "REV", GE: ">=", LE: "<=", EQ: "=", NE: "<>", GT: ">", LT: "<",
}

# ---- expression items: 6-bit codes (tokens.md §2.1) -------------------------------------------
ITEM_CONST = 0x20  # | n (bit count - 1), then 1 or n+1 payload bits
ITEM_READ = 0x30  # | size
ITEM_READ_INDEXED = 0x34  # | size
ITEM_WRITE = 0x38  # | size
ITEM_WRITE_INDEXED = 0x3C  # | size
ITEM_INDEXED = 0x04  # the bit that turns a read or write code into its indexed form

SIZE_BIT, SIZE_NIB, SIZE_BYTE, SIZE_WORD = 0, 1, 2, 3
#: address field width of a variable item, by size
ADDRESS_BITS = (8, 6, 5, 4)
#: how many bits one unit of each size holds
SIZE_BITS = (1, 4, 8, 16)
SIZE_NAMES = ("BIT", "NIB", "BYTE", "WORD")

ADDRESS_FIELD_BITS = 14  # code addresses: 3 low bits, then 11 bits of addr >> 3

# ---- DEBUG / SERIN item markers (tokens.md §4.2, §4.3) ----------------------------------------
FMT_BASE = 0x100  # a number formatter word has this bit
FMT_FIXED = 0x200
FMT_SIGNED = 0x400
FMT_INDICATED = 0x800
FMT_ANY_BASE = 0x1000
FMT_NUM = 0x1106
FMT_SNUM = 0x1506
STR_NO_LENGTH = 0x200  # STR bv without \n: address | 0x200, then 32
REP_MARK = 0x400
SKIP_MARK = 0x400
WAITSTR_MARK = 0x800
WAITSTR_LEN_MARK = 0xA00
WAIT_MARK = 0xC44

DEBUG_BAUD = 84  # 9600 baud, 8N1, true polarity on the BS2
DEBUG_PIN = 16  # the programming port


def formatter_word(base: int, digits: int | None, signed: bool, indicated: bool) -> int:
    """The 16-bit word that selects a DEC/HEX/BIN formatter (tokens.md §4.2).

    *digits* None means "as many as needed" (5 for DEC, 4 for HEX, 16 for BIN).
    """
    default = {10: 5, 16: 4, 2: 16}[base]
    count = default if digits is None else digits
    return (
        FMT_BASE
        | (FMT_FIXED if digits is not None else 0)
        | (FMT_SIGNED if signed else 0)
        | (FMT_INDICATED if indicated else 0)
        | (((16 - count) & 15) << 4)
        | ((16 - base) & 15)
    )

# ---- the BS2 family (modules.md §4): module ids, the codes that move, the new commands --------
MODULE_BS2, MODULE_BS2E, MODULE_BS2SX, MODULE_BS2P, MODULE_BS2PE = 2, 3, 4, 5, 6
MODULE_NAMES = {2: "BS2", 3: "BS2e", 4: "BS2sx", 5: "BS2p", 6: "BS2pe"}
#: the end code of ``var = expr``: the new commands push it up the table on later modules
DONE_BY_MODULE = {2: OP_DONE, 3: 0x1D, 4: 0x1D, 5: 0x1F, 6: 0x1F}
#: DEBUG/DEBUGIN's 9600-baud constant: the BS2sx and BS2p have a different baud-mode table
DEBUG_BAUD_BY_MODULE = {2: DEBUG_BAUD, 3: DEBUG_BAUD, 4: 240, 5: 240, 6: DEBUG_BAUD}
#: opcodes of the module-only commands (GET PUT RUN from the BS2e, the rest BS2p/pe only);
#: a separate table because they reuse codes the BS2 gives to other instructions (0x1A).
FAMILY_OPCODES: dict[str, int] = {
    "GET": 0x1A, "PUT": 0x1B, "RUN": 0x1C, "MAINIO": 0x1D, "AUXIO": 0x1E,
    "LCDIN": 0x2C, "LCDOUT": 0x2D, "LCDCMD": 0x2E,
    "I2CIN_LOW": 0x2F, "I2CIN": 0x30, "I2COUT_LOW": 0x31, "I2COUT": 0x32,
    "POLLRUN": 0x33, "POLLMODE": 0x34, "POLLIN": 0x35, "POLLOUT": 0x36, "POLLWAIT": 0x37,
    "OWOUT": 0x38, "OWIN": 0x39, "IOTERM": 0x3A, "STORE": 0x3B,
}
SPSTR_MARK = 0x1000  # SERIN/input item: SPSTR, then the length expression
