"""Three hosts on one machine: Linux network namespaces joined by veth pairs, for the
multi-host tests (tests/test_multihost.py) and the cross-host latency benchmark
(bench/multihost_latency.py). Needs root and iproute2 (``ip``; ``tc`` for delay/loss).

Topology (the addresses of deploy/multihost/*/router.json5)::

    ops 10.77.2.2 ──── 10.77.2.1 robot 10.77.1.1 ──── 10.77.1.2 compute
       (ticker)       (sim, perception; the hub router)       (planners)

The robot's router only listens; the ops and compute routers connect to it. There is no
ops–compute link, so cutting robot–compute cuts the planners off from the sim *and* the
ticker, while the ticker still hears the sim: the fault the planner timeouts are for.

Every name is unique per run (``ltlfbt-<pid>-<n>-<host>``, interfaces ``to-<peer>`` inside
the namespaces), addresses exist only inside the namespaces, and :class:`Net` deletes its
namespaces on exit, failure included, after killing whatever still runs in them.
:func:`clean_leftovers` removes the namespaces of earlier runs whose process is gone.

    python -m tests.netns clean                 # remove leftovers of crashed runs
    python -m tests.netns observe CONFIG NS     # (inside a namespace) log <NS>/bt/status as JSON lines
"""

from __future__ import annotations

import atexit
import itertools
import json
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

from services.launch import ROOT, Stack

__all__ = ["HOSTS", "LINKS", "MULTIHOST", "Net", "NetStack", "clean_leftovers", "netns_unavailable", "netem_unavailable"]

PREFIX = "ltlfbt-"
HOSTS = ("robot", "compute", "ops")
# (a, b) → (a's address, b's address), each link a /30 of its own.
LINKS: dict[tuple[str, str], tuple[str, str]] = {
    ("robot", "compute"): ("10.77.1.1", "10.77.1.2"),
    ("robot", "ops"): ("10.77.2.1", "10.77.2.2"),
}
MULTIHOST = ROOT / "deploy" / "multihost"
IP = shutil.which("ip") or "/usr/sbin/ip"
TC = shutil.which("tc") or "/usr/sbin/tc"
_counter = itertools.count()


def _run(*cmd: str, check: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    if check and p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: exit {p.returncode}: {p.stderr.strip() or p.stdout.strip()}")
    return p


def netns_unavailable() -> str | None:
    """Why network namespaces cannot be made here, or None when they can."""
    if os.geteuid() != 0:
        return "network namespaces need root (ip netns add)"
    if not Path(IP).exists():
        return f"iproute2 is not installed ({IP} missing)"
    return None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _kill_inside(ns: str) -> None:
    """SIGKILL every process still running in namespace ``ns`` (only test processes run there)."""
    p = _run(IP, "netns", "pids", ns, check=False)
    for tok in p.stdout.split():
        try:
            os.kill(int(tok), signal.SIGKILL)
        except (ProcessLookupError, ValueError):
            pass


def clean_leftovers(prefix: str = PREFIX) -> list[str]:
    """Delete ``ltlfbt-<pid>-…`` namespaces whose creating process is gone; the names deleted."""
    if netns_unavailable():
        return []
    gone = []
    for line in _run(IP, "netns", "list", check=False).stdout.splitlines():
        name = line.split()[0] if line.split() else ""
        m = re.match(re.escape(prefix) + r"(\d+)-", name)
        if m and not _pid_alive(int(m.group(1))):
            _kill_inside(name)
            _run(IP, "netns", "del", name, check=False)
            gone.append(name)
    return gone


class Net:
    """The three namespaces and their links; a context manager that always tears down."""

    def __init__(self, hosts: tuple[str, ...] = HOSTS, links: dict[tuple[str, str], tuple[str, str]] | None = None) -> None:
        self.hosts = hosts
        self.links = dict(LINKS if links is None else links)
        self.tag = f"{PREFIX}{os.getpid()}-{next(_counter)}"
        self.made: list[str] = []
        self._old_sigterm = None

    def ns(self, host: str) -> str:
        return f"{self.tag}-{host}"

    @staticmethod
    def dev(host: str, peer: str) -> str:
        """The interface of ``host`` that faces ``peer``."""
        return f"to-{peer}"

    def addr(self, host: str, peer: str) -> str:
        """``host``'s address on its link to ``peer``."""
        for (a, b), (aa, bb) in self.links.items():
            if (a, b) == (host, peer):
                return aa
            if (b, a) == (host, peer):
                return bb
        raise KeyError(f"no link {host}–{peer}")

    def _ends(self, a: str, b: str) -> list[tuple[str, str]]:
        if (a, b) not in self.links and (b, a) not in self.links:
            raise KeyError(f"no link {a}–{b}")
        return [(a, self.dev(a, b)), (b, self.dev(b, a))]

    def up(self) -> None:
        """Create the namespaces, loopback up in each, the veth pairs with their /30 addresses."""
        why = netns_unavailable()
        if why:
            raise RuntimeError(why)
        clean_leftovers()
        for h in self.hosts:
            _run(IP, "netns", "add", self.ns(h))
            self.made.append(self.ns(h))
            if len(self.made) == 1:
                atexit.register(self.down)  # an interpreter leaving on an exception still tears down
            _run(IP, "-n", self.ns(h), "link", "set", "lo", "up")
        for (a, b), (aa, bb) in self.links.items():
            # Created directly inside both namespaces: no name ever exists in the root namespace.
            _run(IP, "link", "add", "name", self.dev(a, b), "netns", self.ns(a), "type", "veth",
                 "peer", "name", self.dev(b, a), "netns", self.ns(b))
            for h, peer, address in ((a, b, aa), (b, a, bb)):
                _run(IP, "-n", self.ns(h), "addr", "add", f"{address}/30", "dev", self.dev(h, peer))
                _run(IP, "-n", self.ns(h), "link", "set", self.dev(h, peer), "up")

    def reachable(self, a: str, b: str, port: int = 7447, timeout: float = 1.0) -> bool:
        """Whether a TCP connection from ``a`` to ``b``'s address on their link (``port``) opens."""
        code = ("import socket,sys\ntry:\n socket.create_connection((sys.argv[1], int(sys.argv[2])), float(sys.argv[3]))"
                "\nexcept OSError:\n sys.exit(1)")
        return _run(*self.exec_prefix(a), sys.executable, "-c", code, self.addr(b, a), str(port), str(timeout),
                    check=False).returncode == 0

    def cut(self, a: str, b: str) -> None:
        """Take the link a–b down at both ends (``ip link set … down``)."""
        for h, dev in self._ends(a, b):
            _run(IP, "-n", self.ns(h), "link", "set", dev, "down")

    def restore(self, a: str, b: str) -> None:
        """Bring the link a–b up again at both ends."""
        for h, dev in self._ends(a, b):
            _run(IP, "-n", self.ns(h), "link", "set", dev, "up")

    def netem(self, a: str, b: str, *spec: str) -> None:
        """``tc qdisc replace … root netem SPEC`` on both ends of a–b (each direction gets SPEC)."""
        for h, dev in self._ends(a, b):
            _run(IP, "netns", "exec", self.ns(h), TC, "qdisc", "replace", "dev", dev, "root", "netem", *spec)

    def clear_qdisc(self, a: str, b: str) -> None:
        for h, dev in self._ends(a, b):
            _run(IP, "netns", "exec", self.ns(h), TC, "qdisc", "del", "dev", dev, "root", check=False)

    def exec_prefix(self, host: str) -> list[str]:
        return [IP, "netns", "exec", self.ns(host)]

    def down(self) -> None:
        """Kill what still runs in the namespaces, delete them."""
        for name in reversed(self.made):
            _kill_inside(name)
            _run(IP, "netns", "del", name, check=False)
        self.made.clear()
        atexit.unregister(self.down)

    def __enter__(self) -> Net:
        # SIGTERM (a CI timeout, `kill`) unwinds like Ctrl-C, so the teardown (or atexit) runs.
        import threading

        if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
            self._old_sigterm = signal.signal(signal.SIGTERM, _interrupt)
        try:
            self.up()
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.down()
        if self._old_sigterm is not None:
            signal.signal(signal.SIGTERM, self._old_sigterm)
            self._old_sigterm = None


def _interrupt(*_) -> None:
    raise KeyboardInterrupt("SIGTERM")


def netem_unavailable(net: Net, a: str = "robot", b: str = "compute") -> str | None:
    """Why ``tc … netem`` does not work here (e.g. a kernel without sch_netem), or None."""
    if not Path(TC).exists():
        return f"tc is not installed ({TC} missing)"
    p = _run(IP, "netns", "exec", net.ns(a), TC, "qdisc", "add", "dev", net.dev(a, b), "root", "netem",
             "delay", "100ms", "loss", "5%", check=False)
    if p.returncode != 0:
        return f"tc netem unavailable: `tc qdisc add dev {net.dev(a, b)} root netem delay 100ms loss 5%` says " \
               f"{(p.stderr or p.stdout).strip()!r} (the kernel lacks sch_netem)"
    _run(IP, "netns", "exec", net.ns(a), TC, "qdisc", "del", "dev", net.dev(a, b), "root", check=False)
    return None


class NetStack(Stack):
    """A :class:`~services.launch.Stack` whose processes run inside the hosts' namespaces,
    each with its host's config from deploy/multihost/ (``--config``)."""

    def __init__(self, net: Net, logdir: Path, ns: str = "ltlfbt/fetch", configs: Path = MULTIHOST) -> None:
        super().__init__(logdir, port=7447, ns=ns)
        self.net = net
        self.configs = configs
        self.host_of: dict[str, str] = {}

    def config(self, host: str, kind: str = "client") -> Path:
        return self.configs / host / f"{kind}.json5"

    def run_on(self, host: str, label: str, *argv: str) -> subprocess.Popen:
        """``ip netns exec <host's ns> python ARGV``, output in ``<logdir>/<label>.log``."""
        log = (self.logdir / f"{label}.log").open("ab")
        p = subprocess.Popen([*self.net.exec_prefix(host), sys.executable, *argv], cwd=ROOT, env=self.env, stdout=log,
                             stderr=subprocess.STDOUT)
        log.close()
        self.procs[label] = p
        self.host_of[label] = host
        return p

    def start_on(self, host: str, label: str, module: str, *args: str) -> subprocess.Popen:
        """``python -m services.<module> --config <host>/<router|client>.json5 ARGS`` on ``host``."""
        kind = "router" if module == "router" else "client"
        return self.run_on(host, label, "-m", f"services.{module}", "--config", str(self.config(host, kind)), *args)

    def observe(self, host: str = "ops", label: str = "observer") -> subprocess.Popen:
        """A plain client on ``host`` that logs every ``<ns>/bt/status`` (see :func:`statuses`)."""
        return self.run_on(host, label, "-m", "tests.netns", "observe", str(self.config(host)), self.ns)

    def statuses(self, label: str = "observer") -> list[dict]:
        """The ``bt/status`` messages the observer logged: tick, status, stale, planners."""
        out = []
        for line in self.log(label).splitlines():
            if line.startswith("{"):
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError:  # the last line, being written
                    pass
        return out

    def start(self, label: str, module: str, *args: str, env=None) -> subprocess.Popen:
        """Refused: every process of a NetStack runs on a host (:meth:`start_on`)."""
        raise TypeError("NetStack runs every process on a host: use start_on(host, label, module, ...)")

    def routers(self, timeout: float = 30.0) -> None:
        """Start the three routers (robot first: the others connect to it) and wait until they are up."""
        for h in ("robot", "compute", "ops"):
            self.start_on(h, f"router-{h}", "router")
        for h in ("robot", "compute", "ops"):
            if not self.wait_log(f"router-{h}", "up:", timeout):
                raise RuntimeError(f"router on {h} did not start:\n{self.log(f'router-{h}')}")


def _observe(config: str, ns: str) -> int:
    """Print each ``<ns>/bt/status`` as one JSON line (tick, status, stale, planners) until SIGTERM."""
    import zenoh

    from services.common import Stop, make_config
    from services.keys import Keys, Rejects

    stop = Stop()
    rejects = Rejects()

    def on_status(sample) -> None:
        msg = rejects.decode("status", sample.payload, "bt/status")
        if msg is not None:
            print(json.dumps({k: msg[k] for k in ("tick", "status", "stale", "running", "planners")}), flush=True)

    with zenoh.open(make_config("client", file=config)) as s:
        sub = s.declare_subscriber(Keys(ns).bt_status, on_status)
        print("observing", Keys(ns).bt_status, flush=True)
        while not stop.wait(0.2):
            pass
        sub.undeclare()
    return 0


def _main(argv: list[str]) -> int:
    if argv[:1] == ["clean"]:
        for name in clean_leftovers():
            print("deleted", name)
        return 0
    if argv[:1] == ["observe"] and len(argv) == 3:
        return _observe(argv[1], argv[2])
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
