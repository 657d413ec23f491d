"""Child process for the durability test: log events fast through the real EventWriter and print, line by
line, the rows whose commit the log acknowledged (``on_commit``), until killed.

Usage: ``python tests/support/procs/event_writer.py DB RUN ACK_FILE [RATE_HZ]``. Row i of run RUN has reason
"RUN:i"; an ack line is ``A first last`` (rows first..last committed). The parent SIGKILLs this process
and checks that every acknowledged row is in the file.
"""
import os
import sys
import threading
import time

from supervisor.events.writer import EventWriter
from supervisor.events.records import LogEvent


def main(db: str, run: int, ack_path: str, rate_hz: float = 20000.0) -> None:
    ack = open(ack_path, "w", buffering=1)
    lock = threading.Lock()

    def on_commit(seqs: list[int]) -> None:  # writer thread, after COMMIT returned
        lines, first = [], seqs[0]
        for a, b in zip(seqs, seqs[1:] + [None]):
            if b != a + 1:
                lines.append(f"A {first - 1} {a - 1}\n")  # seq n is row n - 1
                first = b
        with lock:
            ack.write("".join(lines))
            ack.flush()

    log = EventWriter(db, queue_size=20000, on_commit=on_commit)
    log.start()
    print("started", os.getpid(), flush=True)
    burst = 50
    i = 0
    t0 = time.monotonic()
    while True:
        for _ in range(burst):
            seq = log.record(LogEvent("command", time.time(), f"{run}:{i}", {"run": run, "i": i, "pad": "x" * 64}))
            assert seq == i + 1, (seq, i)
            i += 1
        ahead_s = i / rate_hz - (time.monotonic() - t0)
        if ahead_s > 0:
            time.sleep(ahead_s)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3], *(float(a) for a in sys.argv[4:5]))
