#!/usr/bin/env python3
"""Decodes every frame of candump logs (`modrob run --capture FILE`) with cantools in strict mode
against protocol/modrob.dbc: `load_file(dbc, strict=True)` and
`get_message_by_frame_id(id).decode(data, allow_truncated=False, allow_excess=False)`, so a frame whose length
differs from the DBC's, or whose multiplexer value the DBC does not define, fails.

Prints decoded/total per traffic kind (the identifier plan of protocol/src/can/ids.rs) and exits
non-zero if any frame fails to decode, a line is not a candump log line, or a log is empty.

    dbc_decode_check.py [--dbc protocol/modrob.dbc] CAPTURE.log...
"""
import argparse
import collections
import re
import sys

import cantools

LINE = re.compile(r"^\((\d+)\.(\d{6})\) (\S+) ([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})(#|##[0-9A-Fa-f])([0-9A-Fa-f]*)$")

# (first id, last id, kind), as in protocol/src/can/ids.rs.
KINDS = [
    (0x000, 0x000, "nmt"),
    (0x080, 0x080, "sync"),
    (0x081, 0x0A0, "emergency"),
    (0x100, 0x107, "command classic"),
    (0x108, 0x17F, "command fd"),
    (0x181, 0x1A0, "feedback"),
    (0x1C1, 0x1E0, "elastic feedback"),
    (0x200, 0x220, "drive control"),
    (0x281, 0x2A0, "motor feedback"),
    (0x481, 0x4A0, "upload segment"),
    (0x581, 0x5A0, "transfer response"),
    (0x601, 0x620, "transfer request"),
    (0x681, 0x6A0, "download segment"),
    (0x701, 0x720, "heartbeat"),
    (0x7E4, 0x7E4, "discovery reply"),
    (0x7E5, 0x7E5, "discovery command"),
]


def kind(frame_id):
    for lo, hi, name in KINDS:
        if lo <= frame_id <= hi:
            return name
    return "unknown 0x%03X" % frame_id


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dbc", default="protocol/modrob.dbc")
    ap.add_argument("--show", type=int, default=5, help="failures to print per kind")
    ap.add_argument("logs", nargs="+")
    args = ap.parse_args()
    db = cantools.database.load_file(args.dbc, strict=True)
    total = collections.Counter()
    ok = collections.Counter()
    shown = collections.Counter()
    bad_lines = 0
    for path in args.logs:
        n = 0
        with open(path) as f:
            for lineno, text in enumerate(f, 1):
                text = text.strip()
                if not text:
                    continue
                m = LINE.match(text)
                if not m:
                    print("%s:%d: not a candump log line: %r" % (path, lineno, text))
                    bad_lines += 1
                    continue
                n += 1
                frame_id = int(m.group(4), 16)
                data = bytes.fromhex(m.group(6))
                k = kind(frame_id)
                total[k] += 1
                try:
                    # Database.decode_message has no allow_excess (cantools 45); Message.decode has.
                    db.get_message_by_frame_id(frame_id).decode(data, allow_truncated=False, allow_excess=False)
                    ok[k] += 1
                except Exception as e:  # cantools raises KeyError, DecodeError, ValueError…
                    if shown[k] < args.show:
                        print("%s:%d: %s: %s" % (path, lineno, text, e))
                    shown[k] += 1
        if n == 0:
            print("%s: no frames" % path)
            bad_lines += 1
    width = max((len(k) for k in total), default=4)
    for k in sorted(total, key=lambda k: [x[2] for x in KINDS].index(k) if k in [x[2] for x in KINDS] else 99):
        print("%-*s %7d / %7d decoded%s" % (width, k, ok[k], total[k], "" if ok[k] == total[k] else "  FAIL"))
    all_ok, all_n = sum(ok.values()), sum(total.values())
    print("%-*s %7d / %7d decoded (%.1f %%)" % (width, "all", all_ok, all_n, 100.0 * all_ok / max(all_n, 1)))
    sys.exit(0 if all_ok == all_n and bad_lines == 0 else 1)


if __name__ == "__main__":
    main()
