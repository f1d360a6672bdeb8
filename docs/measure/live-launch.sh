#!/usr/bin/env bash
# The cost of `etfc launch --foxglove` (docs/visualize.md, "The live view of
# `etfc launch`"): interleaved runs of the 64-agent lockstep network without
# --foxglove, with it and no viewer, and with a viewer subscribed to the scene,
# metrics and events (a minimal Foxglove WebSocket client, below). Prints the
# agents' run time (network.seconds of --json) and /usr/bin/time of each run.
# Usage: bash docs/measure/live-launch.sh [ETFC_BINARY] [PAIRS]
set -euo pipefail
cd "$(dirname "$0")/../.."
B="${1:-target/release/etfc}"
PAIRS="${2:-5}"
R=scenarios/regular-64.toml
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
cat > "$T/viewer.py" <<'PY'
# Subscribes to the advertised channels named on the command line; counts messages.
import base64, json, os, socket, struct, sys, time
port, want = int(sys.argv[1]), sys.argv[2:]
end = time.time() + 60
while True:
    try:
        s = socket.create_connection(("127.0.0.1", port)); break
    except OSError:
        if time.time() > end: sys.exit("the live view never listened")
        time.sleep(0.05)
key = base64.b64encode(os.urandom(16)).decode()
s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
           "Sec-WebSocket-Protocol: foxglove.websocket.v1\r\n\r\n").encode())
buf = b""
while b"\r\n\r\n" not in buf: buf += s.recv(4096)
buf = buf.split(b"\r\n\r\n", 1)[1]
def need(n):
    global buf
    while len(buf) < n:
        d = s.recv(1 << 20)
        if not d: raise EOFError
        buf += d
def frame():
    global buf
    need(2); op, ln, h = buf[0] & 15, buf[1] & 127, 2
    if ln == 126: need(4); ln = struct.unpack(">H", buf[2:4])[0]; h = 4
    elif ln == 127: need(10); ln = struct.unpack(">Q", buf[2:10])[0]; h = 10
    need(h + ln); p = buf[h:h + ln]; buf = buf[h + ln:]; return op, p
def send_text(t):
    p, m = t.encode(), os.urandom(4)
    n = bytes([0x80 | len(p)]) if len(p) < 126 else bytes([0x80 | 126]) + struct.pack(">H", len(p))
    s.sendall(bytes([0x81]) + n + m + bytes(b ^ m[i % 4] for i, b in enumerate(p)))
n = size = 0
try:
    while True:
        op, p = frame()
        if op == 1:
            v = json.loads(p)
            if v.get("op") == "advertise":
                sub = [{"id": c["id"], "channelId": c["id"]} for c in v["channels"] if c["topic"] in want]
                if sub: send_text(json.dumps({"op": "subscribe", "subscriptions": sub}))
        elif op == 2: n += 1; size += len(p)
        elif op == 8: break
except (EOFError, ConnectionError):
    pass
print(f"viewer: {n} messages, {size / 1e6:.1f} MB", file=sys.stderr)
PY
secs() { python3 -c "import json,sys; e=json.load(open(sys.argv[1]))['estimators']['ole']; print(e['network']['seconds'])" "$1"; }
t() { /usr/bin/time -f "%e s wall, %U s user, %S s sys" "$@"; }
for i in $(seq "$PAIRS"); do
  echo "run $i: $(uptime)"
  t "$B" launch "$R" --json > "$T/a.json" 2> "$T/a.err"
  echo "  without --foxglove:     agents $(secs "$T/a.json") s | $(tail -1 "$T/a.err")"
  t "$B" launch "$R" --json --foxglove=127.0.0.1:0 > "$T/b.json" 2> "$T/b.err"
  echo "  --foxglove, no viewer:  agents $(secs "$T/b.json") s | $(tail -1 "$T/b.err")"
  P=$(python3 -c "import socket; s=socket.socket(); s.bind(('127.0.0.1', 0)); print(s.getsockname()[1])")
  python3 "$T/viewer.py" "$P" /ole/scene /ole/metrics /events 2> "$T/v.err" &
  t "$B" launch "$R" --json --foxglove="127.0.0.1:$P" --foxglove-wait 30 > "$T/c.json" 2> "$T/c.err"
  wait
  echo "  --foxglove + a viewer:  agents $(secs "$T/c.json") s | $(tail -1 "$T/c.err") | $(cat "$T/v.err")"
done
