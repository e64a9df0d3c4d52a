"""`status` latency on the control socket while 100 hostile clients hold idle connections, send
partial lines or flood (issue 17: within 100 ms).

    python benches/bench_socket_abuse.py [--clients 100] [--samples 200]

Three processes, as on a bench: the server (`ControlServer` on its thread, as in the daemon),
the hostile clients (`tests/abuse.py`), and this one, the operator: each sample is what
`smactl status` does, a new connection and one `status`; every tenth sample also sends `stop`.
Two ways of abusing: the hostile clients `hold` their connections (closed ones stay closed) or
`storm` (each one the server closes connects again at once). Prints the p50/p99/max latency per
scenario and the server's counters over it. A measurement, not a test: the numbers depend on
the machine and its load.
"""

import argparse
import multiprocessing as mp
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from smactl.config.load import validate_config
from smactl.loop.control import ControlClient, ControlServer

import tests_path  # noqa: F401  (tests/ on the path: the hostile clients)

# isort: split
from abuse import ROLES, Abusers

ENV = {"RUNTIME_DIRECTORY": "/nonexistent", "LOGS_DIRECTORY": "/nonexistent"}
SNAPSHOT = {"state": "running", "actuators": {"wire1": {"mode": "mpc", "strain": 0.02}}}
COUNTERS = ("connections", "idle_closed", "evicted", "throttled")


def serve(path: str, stop: Any) -> None:
    """The server's process, until `stop` (an Event) is set."""
    config = validate_config({"actuator": [{"name": "wire1"}]}, env=ENV)
    with ControlServer(config, Path(path)) as server:
        server.publish_status(SNAPSHOT)
        while not stop.wait(0.03):
            server.drain()  # as the loop does each period


def abuse(path: str, n: int, roles: tuple[str, ...], reconnect: bool, stop: Any) -> None:
    """The hostile clients' process, until `stop` is set."""
    abusers = Abusers(Path(path), n, roles, reconnect).start()
    stop.wait()
    abusers.stop()


def counters(path: Path) -> dict[str, int]:
    with ControlClient(path, timeout=30) as c:
        server = c.status()["server"]
    return {k: server[k] for k in COUNTERS}


def scenario(path: Path, n: int, roles: tuple[str, ...], reconnect: bool, samples: int) -> None:
    stop = mp.Event()
    child = mp.Process(target=abuse, args=(str(path), n, roles, reconnect, stop), daemon=True)
    child.start()
    time.sleep(1.5)  # all connected, the storm on
    before = counters(path)
    lat, stops = [], 0
    for i in range(samples):
        t0 = time.perf_counter()
        with ControlClient(path, timeout=30) as c:
            c.status()
            lat.append(time.perf_counter() - t0)
            if i % 10 == 0:
                stops += c.stop() == {"queued": "stop"}
        time.sleep(0.01)
    after = counters(path)
    stop.set()
    child.join(10)
    lat.sort()
    p50, p99, top = (x * 1e3 for x in (statistics.median(lat), lat[int(0.99 * len(lat))], lat[-1]))
    deltas = " ".join(f"{k} {after[k] - before[k]}" for k in COUNTERS)
    name = f"{'hold' if not reconnect else 'storm'} {'+'.join(roles)}"
    print(
        f"{name:<25} p50 {p50:7.2f} ms  p99 {p99:7.2f} ms  max {top:7.2f} ms  "
        f"stop {stops}/{(samples + 9) // 10}  ({deltas})",
        flush=True,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--clients", type=int, default=100)
    ap.add_argument("--samples", type=int, default=200)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="smactl-", dir="/tmp") as d:
        path = Path(d) / "smactl.sock"
        stop = mp.Event()
        server = mp.Process(target=serve, args=(str(path), stop), daemon=True)
        server.start()
        while not path.exists():
            time.sleep(0.01)
        print(f"`status` with {args.clients} hostile clients, {args.samples} samples each")
        try:
            for reconnect in (False, True):
                for roles in [(r,) for r in ROLES] + [ROLES]:
                    scenario(path, args.clients, roles, reconnect, args.samples)
        finally:
            stop.set()
            server.join(10)


if __name__ == "__main__":
    main()
