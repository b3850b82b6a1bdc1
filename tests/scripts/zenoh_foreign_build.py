#!/usr/bin/env python3
"""Another build's bridge, for tests/tests/bridge.rs: a PyPI ``eclipse-zenoh`` session that
announces itself, as ``echelon-bridge`` does, as host ``--host`` publishing vehicle
``--vehicle``'s status (the liveliness token
``echelon/<swarm>/<vehicle>/status/publishes/<host>``), then sends, every 20 ms until SIGTERM,
a round of four samples on ``echelon/<swarm>/<vehicle>/status``:

1. a valid status of frame k (k = 1, 2, ...): the bytes of ``echelon.messages.Status``, the
   schema ``echelon::Status.v1``, and the layout's fingerprint computed here from
   ``shared/messages/layout.json`` (FNV-1a of the layout's text, as the Rust side does);
2. the same bytes, frame 1000000 + k, under another type's name (``echelon::Tick.v1``);
3. a status's schema and fingerprint with 8 bytes too many;
4. a status of frame 1000000 + k, its schema and size right, with another layout's fingerprint
   (what a build whose struct changed but kept its name and size would send).

A receiving bridge must publish the first on its host and refuse the other three, counting
them. Prints ``rounds <n>`` to stderr as it ends.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path

import zenoh

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "python"))
from echelon.messages import Status  # noqa: E402

BAD_FRAME = 1_000_000


def fingerprint(type_name: str) -> int:
    """The layout fingerprint of ``type_name`` (``echelon_messages::layout::fingerprint``)."""
    types = json.loads((ROOT / "shared/messages/layout.json").read_text())["types"]
    t = next(t for t in types if t["type_name"] == type_name)
    text = f"{t['type_name']} {t['size']} {t['align']}"
    for f in t["fields"]:
        text += f";{f['name']} {f['offset']} {f['size']} {f['element']} {f['count']}"
    h = 0xCBF29CE484222325
    for b in text.encode():
        h ^= b
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--swarm", required=True)
    ap.add_argument("--connect", required=True, metavar="ENDPOINT")
    ap.add_argument("--host", default="py")
    ap.add_argument("--vehicle", default="f9")
    args = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")

    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    signal.signal(signal.SIGINT, lambda *_: done.set())

    status_name = Status.type_name()
    fp = fingerprint(status_name).to_bytes(8, "little")
    other_fp = (fingerprint(status_name) ^ 1).to_bytes(8, "little")
    status_enc = zenoh.Encoding.ZENOH_BYTES.with_schema(status_name)
    tick_enc = zenoh.Encoding.ZENOH_BYTES.with_schema("echelon::Tick.v1")
    key = f"echelon/{args.swarm}/{args.vehicle}/status"

    rounds = 0
    with zenoh.open(conf) as session:
        token = session.liveliness().declare_token(f"{key}/publishes/{args.host}")
        print(f"announced {key} from host {args.host}", file=sys.stderr, flush=True)
        while not done.wait(0.02):
            rounds += 1
            good = bytes(Status(frame=rounds))
            bad = bytes(Status(frame=BAD_FRAME + rounds))
            session.put(key, good, encoding=status_enc, attachment=fp)
            session.put(key, bad, encoding=tick_enc, attachment=fp)
            session.put(key, good + bytes(8), encoding=status_enc, attachment=fp)
            session.put(key, bad, encoding=status_enc, attachment=other_fp)
        token.undeclare()
    print(f"rounds {rounds}", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
