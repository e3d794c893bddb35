"""Generate the bridge firmware's C header from the DBC, so the C code cannot drift from it.

The firmware (``firmware_bridge/firmware/core``) packs and unpacks frames through
the macros written here: ids, lengths, byte offsets, raw ranges and scales of
every signal, the enumerations (``VAL_`` tables) and the F1TENTH servo constants.
The raw ranges are the ones :meth:`Codec.decode` accepts (the DBC range widened
by half an LSB), found with the same floating-point expression the codec uses, so
the firmware accepts exactly the frames the host-side codec accepts.

``python -m resdob.firmware_bridge.cheader OUT.h`` writes the header;
``--check OUT.h`` exits 1 when the file is not what the DBC gives (tests and
``make firmware`` use it).
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path
from typing import Any

from resdob.core import InvalidInputError
from resdob.firmware_bridge import f1tenth
from resdob.firmware_bridge.codec import VESC_MESSAGES, load_database

_ENUMS = (("ESTOP", "source"), ("ESTOP", "reason"), ("HOST_HEARTBEAT", "mode"), ("CAR_HEARTBEAT", "mode"))


def _macro(*parts: str) -> str:
    return "RESDOB_" + "_".join(re.sub(r"[^A-Za-z0-9]", "_", p).upper() for p in parts)


def _accepts(raw: int, sig: Any) -> bool:
    """The codec's decode-side range check for one raw value."""
    v = raw * float(sig.scale) + float(sig.offset)
    half = 0.5 * float(sig.scale)
    return float(sig.minimum) - half <= v <= float(sig.maximum) + half


def raw_range(sig: Any) -> tuple[int, int]:
    """Smallest and largest raw integer of ``sig`` that the codec accepts on receive."""
    lo_t, hi_t = (
        (-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1) if sig.is_signed else (0, (1 << sig.length) - 1)
    )
    scale, offset = float(sig.scale), float(sig.offset)
    guess_lo = max(lo_t, math.floor((float(sig.minimum) - offset) / scale) - 2)
    guess_hi = min(hi_t, math.ceil((float(sig.maximum) - offset) / scale) + 2)
    lo = next((r for r in range(guess_lo, guess_lo + 8) if _accepts(r, sig)), None)
    hi = next((r for r in range(guess_hi, guess_hi - 8, -1) if _accepts(r, sig)), None)
    if lo is None or hi is None or lo > hi:
        raise InvalidInputError(f"cheader: signal {sig.name}: no raw range found near its DBC limits")
    return lo, hi


def render(db: Any | None = None) -> str:
    """The header text for database ``db`` (default: the project DBC)."""
    db = db or load_database()
    out = [
        "/* Generated from resdob.dbc by `python -m resdob.firmware_bridge.cheader`. Do not edit:",
        " * change the DBC and regenerate (a test fails while this file and the DBC disagree). */",
        "#ifndef RESDOB_DBC_H",
        "#define RESDOB_DBC_H",
        "",
    ]
    for msg in db.messages:
        m = msg.name
        out.append(f"/* {m}: sent by {', '.join(msg.senders)} */")
        out.append(f"#define {_macro(m, 'ID')} 0x{msg.frame_id:X}u")
        out.append(f"#define {_macro(m, 'EXTENDED')} {1 if msg.is_extended_frame else 0}")
        out.append(f"#define {_macro(m, 'VESC_ID')} {1 if m in VESC_MESSAGES else 0}")
        out.append(f"#define {_macro(m, 'DLC')} {msg.length}u")
        for sig in msg.signals:
            if sig.byte_order != "big_endian" or sig.start % 8 != 7 or sig.length not in (8, 16, 32):
                raise InvalidInputError(
                    f"cheader: {m}.{sig.name} is not a byte-aligned big-endian 8/16/32-bit signal; "
                    "the firmware's packer handles only those"
                )
            s = (m, sig.name)
            out.append(f"#define {_macro(*s, 'BYTE')} {sig.start // 8}u")
            out.append(f"#define {_macro(*s, 'BITS')} {sig.length}u")
            out.append(f"#define {_macro(*s, 'SIGNED')} {1 if sig.is_signed else 0}")
            if sig.minimum is None or sig.maximum is None:
                raise InvalidInputError(f"cheader: {m}.{sig.name} needs a [min|max] range in the DBC")
            if sig.is_float:
                out.append(f"#define {_macro(*s, 'FLOAT')} 1")
                out.append(f"#define {_macro(*s, 'MIN')} ({float(sig.minimum)!r})")
                out.append(f"#define {_macro(*s, 'MAX')} ({float(sig.maximum)!r})")
            else:
                lo, hi = raw_range(sig)
                out.append(f"#define {_macro(*s, 'FLOAT')} 0")
                out.append(f"#define {_macro(*s, 'SCALE')} ({float(sig.scale)!r})")
                out.append(f"#define {_macro(*s, 'OFFSET')} ({float(sig.offset)!r})")
                out.append(f"#define {_macro(*s, 'RAW_MIN')} ({lo}{'LL' if abs(lo) > 32767 else ''})")
                out.append(f"#define {_macro(*s, 'RAW_MAX')} ({hi}{'LL' if abs(hi) > 32767 else ''})")
        out.append("")
    out.append("/* Value tables (VAL_) */")
    for m, sig_name in _ENUMS:
        choices = db.get_message_by_name(m).get_signal_by_name(sig_name).choices or {}
        for value, name in sorted(choices.items()):
            out.append(f"#define {_macro(m, sig_name, str(name))} {int(value)}u")
    pos = db.get_message_by_name("SERVO_CMD").get_signal_by_name("position")
    scale = float(pos.scale)
    out += [
        "",
        "/* F1TENTH servo mapping (resdob.firmware_bridge.f1tenth): position = GAIN * steer + OFFSET,",
        " * clamped to [MIN, MAX]; the same values as SERVO_CMD.position raw counts. */",
        f"#define RESDOB_SERVO_GAIN ({f1tenth.SERVO_GAIN!r})",
        f"#define RESDOB_SERVO_OFFSET ({f1tenth.SERVO_OFFSET!r})",
        f"#define RESDOB_SERVO_MIN_RAW {round(f1tenth.SERVO_MIN / scale)}u",
        f"#define RESDOB_SERVO_MAX_RAW {round(f1tenth.SERVO_MAX / scale)}u",
        f"#define RESDOB_SERVO_NEUTRAL_RAW {round(f1tenth.SERVO_OFFSET / scale)}u",
        "",
        "#endif /* RESDOB_DBC_H */",
        "",
    ]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Write (or with ``--check``, compare) the generated header."""
    p = argparse.ArgumentParser(prog="python -m resdob.firmware_bridge.cheader", description=__doc__)
    p.add_argument("out", type=Path, help="header path, e.g. firmware_bridge/firmware/core/resdob_dbc.h")
    p.add_argument("--check", action="store_true", help="exit 1 if the file differs from what the DBC gives")
    args = p.parse_args(argv)
    text = render()
    if args.check:
        current = args.out.read_text(encoding="utf-8") if args.out.is_file() else None
        if current != text:
            print(f"{args.out} is out of date with resdob.dbc: regenerate it", file=sys.stderr)
            return 1
        return 0
    args.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
