"""What the live view costs the thread that logs: prints one JSON document.

The time of one :meth:`Recorder.write` of a ``JointState`` (what the daemon logs every
cycle) and of one :meth:`Recorder.body` (the body picture, 10 Hz), with no file, sent to a
:class:`LiveView` (median, p99, max in µs) — with no client, with one client that reads
everything, and with one client subscribed that never reads (the SDK drops its oldest
messages: the cost must not grow). On a robot this runs on the recorder's thread, not the
control loop's; the figures say how much of that thread a 100 Hz daemon takes.

Usage: python bench/foxglove_live.py [--calls N]
"""

from __future__ import annotations

import argparse
import json
import threading
import time

import numpy as np
from websockets.sync.client import connect

from drivers import messages as m
from drivers.foxglove_live import LiveView
from drivers.recorder import BODY_POINTS, TOPICS, Recorder


def _client(port: int, read: bool) -> tuple[object, threading.Event]:
    ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                 max_size=None).__enter__()
    channels = {}
    while len(channels) < len(TOPICS):
        msg = json.loads(ws.recv(timeout=10))
        if msg["op"] == "advertise":
            channels.update({c["topic"]: c["id"] for c in msg["channels"]})
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i, "channelId": channels[t]} for i, t in
        enumerate(("/joints", "/foxglove/body"), start=1)]}))
    stop = threading.Event()
    if read:
        def loop() -> None:
            while not stop.is_set():
                try:
                    ws.recv(timeout=0.1)
                except TimeoutError:
                    pass
                except Exception:
                    return
        threading.Thread(target=loop, daemon=True).start()
    time.sleep(0.5)  # the subscription reaches the server
    return ws, stop


def _stats(us: list[float]) -> dict[str, float]:
    a = np.array(us)
    return {"median_us": round(float(np.median(a)), 1),
            "p99_us": round(float(np.percentile(a, 99)), 1), "max_us": round(float(a.max()), 1)}


def _measure(rec: Recorder, calls: int) -> dict[str, dict[str, float]]:
    q = tuple(0.01 * i for i in range(12))
    x = np.linspace(-400.0, 400.0, BODY_POINTS)
    body = np.column_stack([x, 0.1 * x, np.zeros(BODY_POINTS)])
    joints, bodies = [], []
    for i in range(calls):
        t = i * 10_000_000
        msg = m.JointState(t_s=i * 0.01, target_rad=q, actual_rad=q)
        t0 = time.perf_counter()
        rec.write(t, msg)
        joints.append((time.perf_counter() - t0) * 1e6)
        if i % 10 == 0:
            t0 = time.perf_counter()
            rec.body(t, body)
            bodies.append((time.perf_counter() - t0) * 1e6)
    return {"joints_write": _stats(joints), "body_write": _stats(bodies)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000)
    args = ap.parse_args()
    out = {"calls": args.calls}
    with LiveView(0) as view:
        rec = Recorder(None, live=view)
        out["no_client"] = _measure(rec, args.calls)
        ws, stop = _client(view.port, read=True)
        out["one_reading_client"] = _measure(rec, args.calls)
        stop.set()
        ws.close()
        ws, stop = _client(view.port, read=False)
        out["one_client_not_reading"] = _measure(rec, args.calls)
        ws.close()
        out["live_view_errors"] = view.errors
    without = Recorder(None)
    out["no_live_view"] = _measure(without, args.calls)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
