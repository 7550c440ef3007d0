"""Benchmark: what one CartPole-v1 step costs the Python server, one http_protocol.py
against another, side by side in one run.

Three servers of this tree run at once: "old" with env_server/http_protocol.py as it
is at --old (the rest of the package as here), "new" as it is here, and "off" as here
with the header and body timeouts turned off, the floor that the read deadlines cost
against. Each round steps each server --steps times over one keep-alive connection from
a raw-socket client, the servers in a rotating order. The figure that matters is the
server process's CPU time per request (utime + stime of /proc/PID/stat before and after),
which the client and the machine's other work disturb less than the wall clock; ratios
are taken within a round, then the median. Then the same three protocols alone, in this
process, with a null transport and no env: a difference of a microsecond, which the
servers' figures can hide in the noise of a loaded machine, shows there. Writes
docs/results/bench-step-cpu.json and its section of docs/BENCHMARKS.md.

    .venv/bin/python scripts/bench_step_cpu.py [--old main] [--rounds 32] [--steps 3000]
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as dt
import importlib.util
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import doc_sections
import machine
import numpy as np
import uvicorn
import uvloop
from env_server import http_protocol
from env_server.config import ServerConfig
from procs import python_server  # scripts/procs.py
from uvicorn.server import ServerState

ROOT = Path(__file__).resolve().parents[1]
PROTOCOL = "env-server/env_server/http_protocol.py"
OUT_MD = ROOT / "docs" / "BENCHMARKS.md"
OUT_JSON = ROOT / "docs" / "results" / "bench-step-cpu.json"
SECTION = "step-cpu"
TIMEOUTS_OFF = ["--header-timeout", "0", "--body-timeout", "0"]
MEASURES = ("cpu_us", "run_us", "steps_per_s")  # per step: utime + stime, schedstat; and the rate


def git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, check=True, capture_output=True, text=True).stdout.strip()


def old_tree(rev: str, into: Path) -> Path:
    """This tree's env_server package with http_protocol.py as it is at rev."""
    package = ROOT / "env-server" / "env_server"
    shutil.copytree(package, into / "env_server", ignore=shutil.ignore_patterns("__pycache__"))
    (into / "env_server" / "http_protocol.py").write_text(git("show", f"{rev}:{PROTOCOL}") + "\n")
    return into


def start(path: Path | None, args: list[str]) -> tuple[subprocess.Popen, int]:
    env = dict(os.environ)
    if path is not None:
        env["PYTHONPATH"] = str(path)
        where = subprocess.run(
            [sys.executable, "-c", "import env_server.http_protocol as h; print(h.__file__)"],
            env=env,
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
        assert where.startswith(str(path)), where  # the old protocol, not this tree's
    proc = subprocess.Popen([*python_server("warning"), *args], stdout=subprocess.PIPE, text=True, env=env)
    return proc, int(proc.stdout.readline().strip().rsplit(":", 1)[1])


def cpu_s(pid: int) -> float:
    """utime + stime of the whole process, every thread: counted in clock ticks."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_s(pid: int) -> float:
    """Time on a CPU of the process's threads now alive, from schedstat: to the nanosecond."""
    total = 0
    for task in os.listdir(f"/proc/{pid}/task"):
        try:
            total += int(Path(f"/proc/{pid}/task/{task}/schedstat").read_text().split()[0])
        except FileNotFoundError:
            pass  # a thread that ended: the servers' threads here live as long as they do
    return total / 1e9


class Conn:
    """One keep-alive connection, requests written as a plain client writes them."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port))
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.buf = b""

    @staticmethod
    def request(path: str, body: dict) -> bytes:
        data = json.dumps(body).encode()
        head = (
            f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nAccept: */*\r\n"
            f"Content-Type: application/json\r\nContent-Length: {len(data)}\r\n\r\n"
        )
        return head.encode() + data

    def call(self, raw: bytes) -> dict:
        self.sock.sendall(raw)
        while b"\r\n\r\n" not in self.buf:
            self._recv()
        head, self.buf = self.buf.split(b"\r\n\r\n", 1)
        length = next(int(line[15:]) for line in head.lower().split(b"\r\n") if line.startswith(b"content-length:"))
        while len(self.buf) < length:
            self._recv()
        body, self.buf = self.buf[:length], self.buf[length:]
        assert head.startswith((b"HTTP/1.1 200", b"HTTP/1.1 201")), head + body
        return json.loads(body)

    def _recv(self) -> None:
        chunk = self.sock.recv(65536)
        if not chunk:
            raise ConnectionError("the server closed the connection")
        self.buf += chunk


class Arm:
    def __init__(self, name: str, path: Path | None, args: list[str]) -> None:
        self.name = name
        self.proc, port = start(path, args)
        self.conn = Conn(port)
        iid = self.conn.call(Conn.request("/v1/instances", {"env_id": "CartPole-v1", "seed": 0}))["instance_id"]
        self.reset = Conn.request(f"/v1/instances/{iid}/reset", {"seed": 0})
        self.steps = [Conn.request(f"/v1/instances/{iid}/step", {"action": a}) for a in (0, 1)]
        self.conn.call(self.reset)

    def run(self, n: int) -> dict:
        """n steps (resets between episodes, not counted); server CPU and wall time per step."""
        pid = self.proc.pid
        cpu0, run0, t0 = cpu_s(pid), run_s(pid), time.perf_counter()
        for i in range(n):
            r = self.conn.call(self.steps[i % 2])
            if r["terminated"] or r["truncated"]:
                self.conn.call(self.reset)
        t1, run1, cpu1 = time.perf_counter(), run_s(pid), cpu_s(pid)
        return {"cpu_us": (cpu1 - cpu0) / n * 1e6, "run_us": (run1 - run0) / n * 1e6, "steps_per_s": n / (t1 - t0)}


async def _answer_at_once(scope, receive, send) -> None:
    await receive()
    await send({"type": "http.response.start", "status": 200, "headers": [(b"content-length", b"2")]})
    await send({"type": "http.response.body", "body": b"{}"})


class NullTransport:
    """Takes what a protocol writes, and drops it."""

    def write(self, data: bytes) -> None:
        pass

    def is_closing(self) -> bool:
        return False

    def get_extra_info(self, name: str, default=None):
        return default

    def pause_reading(self) -> None:
        pass

    def resume_reading(self) -> None:
        pass


def protocol_rounds(old: Path, rounds: int, n: int) -> list[dict]:
    """The protocols alone, in this process: a null transport and an app that answers at once,
    so that what is timed is the parsing, the read deadlines and uvicorn's request cycle."""
    spec = importlib.util.spec_from_file_location(
        "env_server.old_http_protocol", old / "env_server" / "http_protocol.py"
    )
    old_protocol = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(old_protocol)
    on, off = ServerConfig(), ServerConfig(header_timeout_s=0, body_timeout_s=0)
    classes = {
        "old": old_protocol.configured(old_protocol.ProblemProtocol, on),
        "new": http_protocol.configured(http_protocol.ProblemProtocol, on),
        "off": http_protocol.configured(http_protocol.ProblemProtocol, off),
    }
    request = Conn.request("/v1/instances/0/step", {"action": 0})

    async def run() -> list[dict]:
        config = uvicorn.Config(
            _answer_at_once, access_log=False, log_level="warning", timeout_keep_alive=on.keep_alive_timeout_s
        )
        config.load()
        protocols = []
        for name, cls in classes.items():
            protocol = cls(config=config, server_state=ServerState(), app_state={})
            protocol.connection_made(NullTransport())
            protocols.append((name, protocol))
        out = []
        for i in range(rounds + 1):  # the first round warms up
            out.append({})
            for name, protocol in protocols[i % 3 :] + protocols[: i % 3]:
                t = time.process_time()
                for _ in range(n):
                    protocol.data_received(request)
                    while protocol.tasks:
                        await asyncio.sleep(0)
                out[-1][name] = {"cpu_us": (time.process_time() - t) / n * 1e6}
        return out[1:]

    return uvloop.run(run())


def spread(values: list[float]) -> dict:
    q1, m, q3 = np.percentile(values, [25, 50, 75])
    return {"median": float(m), "iqr": [float(q1), float(q3)]}


def summarize(rounds: list[dict]) -> dict:
    measures = list(rounds[0]["old"])
    out = {name: {k: spread([r[name][k] for r in rounds]) for k in measures} for name in rounds[0]}
    for num, den in (("new", "old"), ("off", "old"), ("new", "off")):
        ratio = {k: [r[num][k] / r[den][k] for r in rounds] for k in measures}
        out[f"{num}/{den}"] = {k: spread(v) for k, v in ratio.items()}
        out[f"{num}/{den}"]["rounds_less"] = {k: sum(x < 1 for x in v) for k, v in ratio.items()}
    return out


def write_markdown(r: dict) -> None:
    s, m, n = r["summary"], r["machine"], r["rounds"]
    link = os.path.relpath(OUT_JSON, OUT_MD.parent)

    def iqr(d: dict, nd: int) -> str:
        return f"{d['median']:.{nd}f} ({d['iqr'][0]:.{nd}f}-{d['iqr'][1]:.{nd}f})"

    lines = [
        "## Python server: what the read deadlines cost a step",
        "",
        f"`{r['command']}`, {m['date']}, on {m['cpu']} ({m['nproc']} CPUs, load average "
        f"{m['loadavg']}, git {m['git']}); {r['rounds']} rounds of {r['steps']} CartPole-v1 "
        f"steps on each server, interleaved; raw results in [{link}]({link}).",
        "",
        f"old: `http_protocol.py` at {r['old']}; new: this tree's; off: this tree's with "
        "`--header-timeout 0 --body-timeout 0`. Medians over the rounds (IQR); for a ratio, "
        "in how many rounds it was below 1.",
        "",
        "CPU per step: utime + stime of /proc/PID/stat (counted in clock ticks, "
        f"{1e6 / os.sysconf('SC_CLK_TCK') / r['steps']:.2f} us a step here), and the threads' time on a CPU from "
        "/proc/PID/task/*/schedstat (to the nanosecond).",
        "",
        "| server | CPU per step, stat (us) | CPU per step, schedstat (us) | steps/s |",
        "|---|---:|---:|---:|",
    ]
    for name in ("old", "new", "off"):
        d = s[name]
        lines.append(f"| {name} | {iqr(d['cpu_us'], 1)} | {iqr(d['run_us'], 1)} | {iqr(d['steps_per_s'], 0)} |")
    lines += ["", "| ratio, within a round | CPU, stat | CPU, schedstat | steps/s |", "|---|---:|---:|---:|"]
    for key in ("new/old", "off/old", "new/off"):
        d = s[key]
        cells = [f"{iqr(d[k], 3)}, {d['rounds_less'][k]} of {n} lower" for k in MEASURES]
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    p = r["in_process"]
    lines += [
        "",
        f"In process, the protocols alone ({r['requests']} requests to each a round, a null "
        "transport, an app that answers at once: the parsing, the read deadlines and uvicorn's "
        "request cycle), process CPU per request:",
        "",
        "| protocol | CPU per request (us) | ratio, within a round |",
        "|---|---:|---:|",
    ]
    for name, key in (("old", ""), ("new", "new/old"), ("off", "off/old")):
        ratio = f"{key} {iqr(p[key]['cpu_us'], 3)}, {p[key]['rounds_less']['cpu_us']} of {n} lower" if key else ""
        lines.append(f"| {name} | {iqr(p[name]['cpu_us'], 2)} | {ratio} |")
    doc_sections.write_section(OUT_MD, SECTION, "scripts/bench_step_cpu.py", lines, "# Benchmarks")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--old", default="main", help="the revision whose http_protocol.py is 'old' (default: %(default)s)")
    ap.add_argument("--rounds", type=int, default=32)
    ap.add_argument("--steps", type=int, default=3000, help="measured steps per server per round")
    ap.add_argument("--warmup", type=int, default=500, help="steps per server before the rounds")
    ap.add_argument("--requests", type=int, default=5000, help="requests per protocol per round, in process")
    ap.add_argument("--no-write", action="store_true", help="print the results only")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        arms = [
            Arm("old", old_tree(args.old, Path(tmp)), []),
            Arm("new", None, []),
            Arm("off", None, TIMEOUTS_OFF),
        ]
        try:
            for arm in arms:
                arm.run(args.warmup)
            rounds = []
            for i in range(args.rounds):
                order = arms[i % len(arms) :] + arms[: i % len(arms)]
                rounds.append({arm.name: arm.run(args.steps) for arm in order})
                print(f"round {i + 1}: " + json.dumps(rounds[-1]), file=sys.stderr, flush=True)
        finally:
            for arm in arms:
                arm.proc.terminate()
                arm.proc.wait(30)
        in_process = protocol_rounds(Path(tmp), args.rounds, args.requests)
    result = {
        "command": "scripts/bench_step_cpu.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "old": git("rev-parse", "--short", args.old),
        # the two files measured, as git names their contents
        "protocol_blobs": {"old": git("rev-parse", f"{args.old}:{PROTOCOL}"), "new": git("hash-object", PROTOCOL)},
        "rounds": args.rounds,
        "steps": args.steps,
        "requests": args.requests,
        "machine": {
            "date": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "cpu": machine.cpu_model(),
            "nproc": os.cpu_count(),
            "loadavg": machine.loadavg(),
            "git": git("rev-parse", "--short", "HEAD") + ("+" if git("status", "--porcelain", "env-server") else ""),
        },
        "summary": summarize(rounds),
        "rounds_raw": rounds,
        "in_process": summarize(in_process),
        "in_process_raw": in_process,
    }
    print(json.dumps({k: result[k] for k in ("summary", "in_process")}, indent=1))
    if not args.no_write:
        OUT_JSON.write_text(json.dumps(result, indent=1) + "\n")
        write_markdown(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
