"""Per-process health: message counts, drops, CPU and memory, published once a second.

Every service makes one :class:`Health` and counts what it takes in (``rx``) and sends out
(``tx``) per message kind; a daemon thread puts ``<ns>/health/<service>/<instance>`` every
``period`` seconds with those counters, the :class:`~services.keys.Rejects` counts (what
the service dropped as malformed, per source), CPU seconds and resident memory. Observers
difference two samples for rates (``bench/stack_rates.py``); tests read the drop counts.

Counting is a dict increment in the caller's thread; the publishing thread copies the dicts
(one C-level copy under the GIL), so nothing here locks the service's main loop.
"""

from __future__ import annotations

import os
import resource
import threading
import time

from .keys import Keys, Rejects, encode

__all__ = ["Health"]


class Health:
    """Counters of one process and the thread that publishes them."""

    def __init__(self, session, keys: Keys, service: str, instance: str, rejects: Rejects,
                 period: float = 1.0) -> None:
        self.service, self.instance, self.rejects, self.period = service, instance, rejects, period
        self.rx: dict[str, int] = {}
        self.tx: dict[str, int] = {}
        self.started = time.monotonic()
        self._pub = session.declare_publisher(keys.health(service, instance))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"health-{service}", daemon=True)
        self._thread.start()

    def got(self, kind: str, n: int = 1) -> None:
        """Count ``n`` messages of ``kind`` taken in."""
        self.rx[kind] = self.rx.get(kind, 0) + n

    def sent(self, kind: str, n: int = 1) -> None:
        """Count ``n`` messages of ``kind`` sent out."""
        self.tx[kind] = self.tx.get(kind, 0) + n

    def latest(self, sub, kind: str) -> dict | None:
        """Every message waiting in ``sub`` counted and decoded; the newest valid one (None if none).

        A malformed message is dropped and counted by ``rejects``; it never hides a good one.
        """
        last = None
        while (s := sub.try_recv()) is not None:
            self.got(kind)
            last = self.rejects.decode(kind, s.payload, str(s.key_expr)) or last
        return last

    def snapshot(self) -> dict:
        """The fields of one ``health`` message."""
        cpu = os.times()
        rss_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return dict(service=self.service, instance=self.instance, pid=os.getpid(), t=time.time(),
                    uptime=time.monotonic() - self.started, cpu=cpu.user + cpu.system, rss_max=rss_kib * 1024,
                    rx=dict(self.rx), tx=dict(self.tx), rejected=dict(self.rejects.counts))

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            try:
                self._pub.put(encode("health", **self.snapshot()))
            except Exception:  # noqa: BLE001 - a closing session: the next beat or close() ends us
                if self._stop.is_set():
                    return

    def close(self) -> None:
        """Stop publishing (before the session closes)."""
        self._stop.set()
        self._thread.join(timeout=2 * self.period)
