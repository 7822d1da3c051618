"""A ground-control station's UDP port, as QGroundControl listens on 14550, made of pymavlink
(PyPI): it waits for the messages named and prints each first one as a JSON line.

  gcs_listen.py UDP_PORT TIMEOUT_S TYPE[:FIELD=VALUE]...

Prints `listening` once bound, then one JSON line per TYPE first seen (with FIELD at VALUE,
when given: `CAMERA_TRACKING_GEO_STATUS:tracking_status=1` for an active track), its fields
and the sending system and component; exits 0 once every one was seen, 1 otherwise.
"""

import json
import os
import sys
import time

os.environ["MAVLINK20"] = "1"  # before the import, or the gimbal and camera messages are missing
from pymavlink import mavutil  # noqa: E402


def main(port, timeout_s, wanted):
    link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    print("listening", flush=True)
    deadline = time.monotonic() + timeout_s
    # Each wanted type, with the field and value it must show (or none).
    missing = {}
    for w in wanted:
        kind, _, condition = w.partition(":")
        field, _, value = condition.partition("=")
        missing[kind] = (field, value) if field else None
    while missing and time.monotonic() < deadline:
        m = link.recv_match(type=list(missing), blocking=True, timeout=0.5)
        if m is None:
            continue
        condition = missing[m.get_type()]
        if condition and str(getattr(m, condition[0])) != condition[1]:
            continue
        del missing[m.get_type()]
        # NaN (a field the sender does not know) as null, so any JSON reader takes the line.
        fields = {k: (None if isinstance(v, float) and v != v else v) for k, v in m.to_dict().items()}
        fields["src"] = [m.get_srcSystem(), m.get_srcComponent()]
        print(json.dumps(fields, default=str), flush=True)
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], float(sys.argv[2]), sys.argv[3:]))
