"""Long STATUSTEXTs sent from several threads at once reach the ground station whole:
each text's chunks under one id of its own (MAVLink 2 ``id``/``chunk_seq``), over a real
UDP link on 127.0.0.1."""

from __future__ import annotations

import threading
import time
from collections import defaultdict

from capture.link import VehicleLink
from capture.mavlink_io import connect, mavlink as M
from tests.mavlink_helpers import free_port

THREADS, TEXTS = 4, 8


def test_concurrent_long_texts_keep_their_chunks_together() -> None:
    port = free_port()
    link = VehicleLink(f"udpin:127.0.0.1:{port}").start()
    gcs = connect(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    try:
        # capture answers the peers it has heard: make it hear the ground station
        end = time.monotonic() + 5.0
        while not link.conn.clients and time.monotonic() < end:
            gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            time.sleep(0.05)
        assert link.conn.clients, "capture never heard the ground station"

        send = link.send

        def slow_send(msg: object) -> None:  # widen the window between two chunks
            send(msg)
            time.sleep(0.001)

        link.send = slow_send  # type: ignore[method-assign]
        texts = {f"thread {t} text {i}: " + "x" * (60 + 7 * i) for t in range(THREADS)
                 for i in range(TEXTS)}
        by_thread = defaultdict(list)
        for text in sorted(texts):
            by_thread[text.split(" text")[0]].append(text)

        def run(mine: list[str]) -> None:
            for text in mine:
                link.send_statustext(M.MAV_SEVERITY_WARNING, text)

        workers = [threading.Thread(target=run, args=(m,)) for m in by_thread.values()]
        for w in workers:
            w.start()
        chunks: dict[int, list[tuple[int, str]]] = defaultdict(list)
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            msg = gcs.recv_match(type="STATUSTEXT", blocking=True, timeout=0.05)
            if msg is not None:
                chunks[msg.id].append((msg.chunk_seq, msg.text))
            elif not any(w.is_alive() for w in workers):
                break
        for w in workers:
            w.join(5)
    finally:
        link.stop()
        gcs.close()
    assert len(chunks) == len(texts), f"{len(chunks)} ids for {len(texts)} texts"
    joined = set()
    for text_id, parts in chunks.items():
        seqs = [s for s, _ in parts]
        assert seqs == list(range(len(parts))), (text_id, seqs)
        joined.add("".join(t for _, t in parts))
    assert joined == texts
