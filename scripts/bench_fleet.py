"""Fleet benchmark: env-server as containers (a fleet of replicas), in one run.

1. Step round trip, CartPole-v1, one env (`bench_client single`): a host
   client against a host env-server on loopback (a), against a client in a
   container stepping an env-server container by name on a user-defined
   docker network (b); (a) and (b) alternate over the rounds and their ratio
   is taken within each round.
2. env-steps/s of 16 actors spread over 1, 2 and 4 env-server containers
   (`bench_client fleet`: one vector instance per replica, stepped in
   lockstep, the replicas concurrently, as the agent's VecEnv), CartPole-v1
   and a MuJoCo env, the client in a container on the same network.

Writes its section of docs/BENCHMARKS.md and the raw results, every round, to
docs/results/bench-fleet.json, which the section links.

    .venv/bin/python scripts/bench_fleet.py [--image env-server:dev] [--client-image local/debian:bookworm-slim]
    .venv/bin/python scripts/bench_fleet.py --quick      # a smoke run
    .venv/bin/python scripts/bench_fleet.py --from-json docs/results/bench-fleet.json
                          # rewrite the section from saved results, measuring nothing

Images are never pulled: both must be on the machine (docker/env-server.Dockerfile
builds the server's). Every container and the network carry this run's name and
label and are removed at the end, on an error and on Ctrl-C or SIGTERM too.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

import bench  # scripts/bench.py: server start/stop, CPU time, medians over rounds, the page
import doc_sections  # scripts/doc_sections.py
import machine  # scripts/machine.py
from procs import python_server  # scripts/procs.py

ROOT = bench.ROOT
OUT_MD = ROOT / "docs" / "BENCHMARKS.md"
OUT_JSON = ROOT / "docs" / "results" / "bench-fleet.json"
SECTION = "fleet-bench"
#: Where the client binary is mounted in its container.
CLIENT_IN_CONTAINER = "/usr/local/bin/bench_client"
#: The port the image's server listens on.
PORT = 8000
LABEL = "env-server-bench-fleet"


def log(msg: str) -> None:
    print(f"[bench_fleet] {msg}", file=sys.stderr, flush=True)


def docker(*args: str, check: bool = True, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run(["docker", *args], capture_output=True, text=True, check=check, timeout=timeout)


def client_json(cmd: list[str], timeout: float = 600.0) -> dict:
    """Run a bench_client command line; its JSON report."""
    log("$ " + " ".join(shlex.quote(c) for c in cmd))
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    if res.returncode != 0:
        raise RuntimeError(f"bench_client failed ({res.returncode}): {res.stderr.strip()[-2000:]}")
    return json.loads([ln for ln in res.stdout.splitlines() if ln.startswith("{")][-1])


class Fleet:
    """This run's docker network, its env-server replicas and the client container.

    The token is in this process's environment: docker takes it from there
    (`-e ENV_SERVER_TOKEN`), so it is on no command line."""

    def __init__(self, image: str, client_image: str, replicas: int, log_dir: Path):
        self.name = f"bench-fleet-{os.getpid()}-{secrets.token_hex(3)}"
        self.image, self.client_image, self.log_dir = image, client_image, log_dir
        self.servers = [f"{self.name}-srv{i + 1}" for i in range(replicas)]
        self.client = f"{self.name}-client"

    def __enter__(self) -> Fleet:
        try:
            self._start()
        except BaseException:
            self.remove()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.remove()

    def _start(self) -> None:
        for img in (self.image, self.client_image):
            if docker("image", "inspect", img, check=False).returncode != 0:
                raise SystemExit(f"image {img} is not on this machine (this script never pulls)")
        docker("network", "create", "--label", f"{LABEL}={self.name}", self.name)
        common = ["run", "-d", "--rm", "--pull", "never", "--network", self.name, "--label", f"{LABEL}={self.name}"]
        for s in self.servers:
            docker(
                *common,
                "--name",
                s,
                "-e",
                "ENV_SERVER_TOKEN",
                "-e",
                f"ENV_SERVER_ALLOW_HOSTS={s}",
                self.image,
                "--log-level",
                "warning",
            )
        docker(
            *common,
            "--name",
            self.client,
            "--user",
            "10001",
            "-e",
            "ENV_SERVER_TOKEN",
            "-v",
            f"{bench.CLIENT}:{CLIENT_IN_CONTAINER}:ro",
            "--entrypoint",
            "sleep",
            self.client_image,
            "infinity",
        )
        deadline = time.monotonic() + 180
        waiting = list(self.servers)
        while waiting:
            health = docker("inspect", "-f", "{{.State.Health.Status}}", *waiting, check=False).stdout.split()
            if health and all(h == "healthy" for h in health):
                break
            if time.monotonic() > deadline or "unhealthy" in health or len(health) < len(waiting):
                logs = docker("logs", "--tail", "20", waiting[0], check=False)
                raise RuntimeError(f"replicas not healthy ({health}): {logs.stdout}{logs.stderr}")
            time.sleep(1)
        log(f"network {self.name}: {len(self.servers)} replicas healthy, client container up")

    def url(self, server: str) -> str:
        return f"http://{server}:{PORT}"

    def pid(self, server: str) -> int | None:
        """The replica's server process on this host (the image's entrypoint)."""
        out = docker("inspect", "-f", "{{.State.Pid}}", server, check=False).stdout.strip()
        return int(out) if out.isdigit() and out != "0" else None

    def versions(self) -> dict:
        """Python and the packages the image's server runs on."""
        code = (
            "import json, platform; from importlib import metadata as m; "
            "print(json.dumps({'python': platform.python_version(), "
            "**{p: m.version(p) for p in ('env-server', 'gymnasium', 'numpy', 'mujoco', 'uvicorn')}}))"
        )
        out = docker("exec", self.servers[0], "python3", "-c", code, check=False).stdout.strip()
        return json.loads(out) if out.startswith("{") else {}

    def run_client(self, args: list[str]) -> dict:
        return client_json(["docker", "exec", "-e", "ENV_SERVER_TOKEN", self.client, CLIENT_IN_CONTAINER, *args])

    def remove(self) -> None:
        """Every container and network of this run, whatever state the run is in."""
        for s in self.servers:  # their last words, for a failed run
            out = docker("logs", "--tail", "50", s, check=False)
            if out.returncode == 0:
                self.log_dir.mkdir(parents=True, exist_ok=True)
                (self.log_dir / f"{s.rsplit('-', 1)[1]}.log").write_text(out.stdout + out.stderr)
        ids = docker("ps", "-aq", "--filter", f"label={LABEL}={self.name}", check=False).stdout.split()
        if ids:
            docker("rm", "-f", *ids, check=False)
        docker("network", "rm", self.name, check=False)
        left = docker("ps", "-aq", "--filter", f"label={LABEL}={self.name}", check=False).stdout.split()
        log(f"removed network {self.name} and its containers" + (f" (left: {left})" if left else ""))


def replica_cpu(fleet: Fleet, servers: list[str], run) -> dict:
    """`run()`'s report with `replica_cpu`: the CPUs the replicas kept busy meanwhile, together."""
    pids = [fleet.pid(s) for s in servers]
    c0, t0 = [bench.cpu_seconds(p) if p else None for p in pids], time.monotonic()
    res = run()
    c1, wall = [bench.cpu_seconds(p) if p else None for p in pids], time.monotonic() - t0
    if None not in c0 + c1:
        res["replica_cpu"] = sum(b - a for a, b in zip(c0, c1)) / wall
    return res


def measure(fleet: Fleet, a: argparse.Namespace, r: dict) -> None:
    """Fill `r["rounds"]`: each round (a) then (b), then the fleet, every env and replica count."""
    host_env = {**os.environ, "PYTHONPATH": str(ROOT / "env-server"), "PYTHONUNBUFFERED": "1"}
    srv, url = bench.start_server(
        python_server("warning"),
        "host-env-server",
        a.log_dir,
        env=host_env,
    )
    rounds = r["rounds"]
    single = ["single", "--env", "CartPole-v1", "--steps", str(a.single_steps // a.rounds)]
    try:
        for i in range(a.rounds):
            log(f"round {i + 1}/{a.rounds}, load {machine.loadavg()}")
            rounds.setdefault("loadavg", []).append(machine.loadavg())
            d = bench.run_client([single[0], "--url", url, *single[1:]])
            rounds.setdefault("host", []).append(d)
            log(f"   host -> host: {d['p50_us']:.0f} µs p50, {d['steps_per_s']:.0f} steps/s")
            first = fleet.servers[0]
            d = fleet.run_client([single[0], "--url", fleet.url(first), *single[1:]])
            rounds.setdefault("container", []).append(d)
            log(f"   container -> container: {d['p50_us']:.0f} µs p50, {d['steps_per_s']:.0f} steps/s")
            for env, steps in ((e, a.fleet_steps[e] // a.rounds) for e in a.envs):
                for n in a.replicas:
                    servers = fleet.servers[:n]
                    args = ["fleet", "--num-envs", str(a.num_envs), "--env", env, "--steps", str(steps)]
                    for s in servers:
                        args += ["--url", fleet.url(s)]
                    d = replica_cpu(fleet, servers, lambda args=args: fleet.run_client(args))
                    rounds.setdefault("fleet", {}).setdefault(env, {}).setdefault(str(n), []).append(d)
                    log(f"   {env} x{a.num_envs} on {n}: {d['env_steps_per_s']:,.0f} env-steps/s")
    finally:
        bench.stop(srv)


def summarize(r: dict) -> None:
    """Medians over the rounds, and the ratios taken within each round."""
    rounds = r["rounds"]
    r["single"] = {k: bench.combine(rounds[k]) for k in ("host", "container")}
    r["single"]["ratio"] = {
        k: [c[k] / h[k] for h, c in zip(rounds["host"], rounds["container"])]
        for k in ("p50_us", "p99_us", "steps_per_s")
    }
    r["fleet"] = {}
    for env, by_n in rounds["fleet"].items():
        one = by_n["1"]
        r["fleet"][env] = {
            n: {**bench.combine(ds), "scaling": [d["env_steps_per_s"] / o["env_steps_per_s"] for d, o in zip(ds, one)]}
            for n, ds in by_n.items()
        }


def loaded(m: dict) -> bool:
    """Whether the 1-minute load average at the start was above the brief's quiet bound (3)."""
    return float((m.get("loadavg_start") or "0").split()[0]) >= 3


def _versions(v: dict) -> str:
    return ", ".join(f"{'Python' if k == 'python' else k} {x}" for k, x in v.items()) or "(unknown)"


def write_markdown(r: dict, path: Path, json_path: Path) -> None:
    m, cfg, s = r["machine"], r["config"], r["single"]
    fmt = bench.fmt
    nproc = m["nproc"]
    L = [
        "## Env-server fleet: containers and replicas",
        "",
        "Written by `scripts/bench_fleet.py`; do not edit by hand. Client, replicas and the host "
        "server all run on this one machine, unpinned; the ratios are taken within each round.",
        "",
        "### Machine",
        "",
        f"- date: {m['date']}, commit `{m['git']}`",
        f"- CPU: {m['cpu']}, **nproc = {nproc}**, memory {m['memory']}, Linux {m['kernel']}; docker {m.get('docker')}",
        f"- images: server `{cfg['image']}` ({m.get('image_id')}), client `{cfg['client_image']}` "
        f"({m.get('client_image_id')})",
        f"- servers: in the image {_versions(m.get('image_versions') or {})}; on the host (the venv) Python "
        f"{m['python']}, env-server {m['env-server']}, gymnasium {m['gymnasium']}, numpy {m['numpy']}; "
        "both `python -m env_server serve --log-level warning`, its defaults otherwise (busy-poll 250 µs)",
        f"- load average (1, 5, 15 min) at the start: {m.get('loadavg_start')}, at the end: "
        f"{m.get('loadavg_end')}; before each round: {', '.join(map(str, r['rounds'].get('loadavg', [])))}",
        f"- {m['rustc']}; client: `target/release/examples/bench_client` (tokio current-thread runtime)",
    ]
    if loaded(m):
        L.append(
            "- **The machine was loaded (1-minute load average 3 or more at the start: other work "
            "shared its cores): every figure here is lower and noisier than on a quiet machine, "
            "and the replica scaling most of all.**"
        )
    L += [
        "",
        "Reproduce:",
        "",
        "```sh",
        ".venv/bin/python scripts/bench_fleet.py   # builds the client: cargo build --release -p protocol "
        "--example bench_client",
    ]
    if r.get("argv"):
        L.append(
            ".venv/bin/python scripts/bench_fleet.py " + " ".join(shlex.quote(x) for x in r["argv"]) + "   # this run"
        )
    L += [
        "```",
        "",
        "### Step round trip: container to container against host to host",
        "",
        f"CartPole-v1, one env, `bench_client single` ({s['host']['steps']:,} timed steps each, over "
        f"{cfg['rounds']} rounds, (a) then (b) in each). (a): client and `python -m env_server serve` "
        "on the host, over loopback. (b): the client binary bind-mounted into a "
        f"`{cfg['client_image']}` container (`--user 10001`), stepping an env-server container by "
        "name over a user-defined docker network (a bridge: each side's veth, no published port, "
        "no NAT). Medians over the rounds of each round's own percentile or rate; the ratio is (b) / (a) "
        "within each round.",
        "",
        "| path | p50 µs | p99 µs | steps/s |",
        "|---|---:|---:|---:|",
    ]
    for key, label in (
        ("host", "(a) host to host, loopback"),
        ("container", "(b) container to container, docker network"),
    ):
        d = s[key]
        L.append(f"| {label} | {fmt(d['p50_us'], 1)} | {fmt(d['p99_us'], 1)} | {fmt(d['steps_per_s'])} |")
    ratio = s["ratio"]
    cells = []
    for k in ("p50_us", "p99_us", "steps_per_s"):
        xs = ratio[k]
        cells.append(f"**{statistics.median(xs):.2f}x** ({', '.join(f'{x:.2f}' for x in xs)})")
    L.append("| (b) / (a), median (rounds) | " + " | ".join(cells) + " |")
    L += [
        "",
        f"### {cfg['num_envs']} actors over 1, 2 and 4 replicas",
        "",
        f"`bench_client fleet`: {cfg['num_envs']} copies spread over the replicas as the agent's `VecEnv` "
        "spreads them (one sync vector instance per replica, equal shares), every copy stepped once per "
        "lockstep step with random valid actions, the replicas' requests concurrent, the client in a "
        "container on the same network. env-steps/s is copies x lockstep steps over the timed loop's "
        "wall time; the latency is a whole lockstep step's (the slowest replica's). *replica CPUs*: "
        "CPU seconds the replicas' server processes used together per second of the client's whole "
        "run (its start, instance creation and warm-up included, so a little low). Medians over "
        f"{cfg['rounds']} rounds; the scaling is against 1 replica within each round. Timed lockstep "
        "steps per run: " + ", ".join(f"{e} {cfg['fleet_steps'][e] // cfg['rounds']:,}" for e in cfg["envs"]) + ".",
        "",
        "| env | replicas | copies each | env-steps/s | vs 1 replica (rounds) | lockstep p50 ms | p99 ms "
        "| replica CPUs |",
        "|---|---:|---|---:|---:|---:|---:|---:|",
    ]
    for env, by_n in r["fleet"].items():
        for n, d in by_n.items():
            sc = d["scaling"]
            L.append(
                f"| {env} | {n} | {'+'.join(map(str, d['copies']))} | {fmt(d['env_steps_per_s'])} | "
                f"{statistics.median(sc):.2f}x ({', '.join(f'{x:.2f}' for x in sc)}) | {d['p50_us'] / 1000:.2f} | "
                f"{d['p99_us'] / 1000:.2f} | {fmt(d.get('replica_cpu'), 2)} |"
            )
    per = "; ".join(f"{env}: **{fmt(by_n['1']['env_steps_per_s'])} env-steps/s**" for env, by_n in r["fleet"].items())
    L += [
        "",
        "### Sizing a fleet",
        "",
        f"- env-steps/s per replica (one replica, {cfg['num_envs']} copies, this machine): {per}. A fleet "
        "that has to deliver R env-steps/s needs about R / that many replicas, **each with a core of its "
        "own**: a replica is one Python process, and it steps its envs on one core.",
        f"- This machine has **{nproc} cores**, shared by the client, the replicas and any other work. "
        f"Replicas beyond {nproc} cannot scale here: they only take turns on the same cores, so the 4-replica "
        "rows measure contention, not what 4 replicas on 4 cores would give. Scaling beyond the core "
        "count needs more cores or more machines.",
        "- The lockstep step waits for its slowest replica, so one slow or shared replica holds back all the actors.",
    ]
    worse = [
        f"{env} {n} replicas {statistics.median(d['scaling']):.2f}x"
        for env, by_n in r["fleet"].items()
        for n, d in by_n.items()
        if 1 < int(n) <= nproc and statistics.median(d["scaling"]) < 1
    ]
    if worse:
        L.append(
            f"- In this run even replicas within the core count gave fewer env-steps/s than one ({', '.join(worse)}): "
            "with the cores already busy (see the load average) a second replica got no core of its own, "
            "while every replica adds its own per-request work (HTTP, JSON, a wake-up) to each lockstep "
            "step, which waits for the slowest. So the per-replica figure above is what a replica gives "
            "sharing a loaded machine, less than one on a core of its own."
        )
    L.append("")
    notes = list(r.get("notes", []))
    if notes:
        L += ["### Notes", "", *[f"- {n}" for n in notes], ""]
    link = Path(os.path.relpath(json_path, path.parent)).as_posix()
    L += [f"Raw results (every round, every measurement, the machine): [{link}]({link}).", ""]
    doc_sections.write_section(path, SECTION, "scripts/bench_fleet.py", L, doc_sections.BENCHMARKS_INTRO)


def machine_info(a: argparse.Namespace) -> dict:
    m = bench.machine_info()
    for k in ("orjson", "uvicorn", "flask", "werkzeug"):  # bench.py's, not this one's
        m.pop(k, None)

    def image_id(img: str) -> str | None:
        out = docker("image", "inspect", "-f", "{{.Id}}", img, check=False).stdout.strip()
        return out.split(":")[-1][:12] or None

    m["docker"] = docker("version", "-f", "{{.Server.Version}}", check=False).stdout.strip() or None
    m["image_id"], m["client_image_id"] = image_id(a.image), image_id(a.client_image)
    return m


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description="env-server fleet benchmark; writes docs/BENCHMARKS.md")
    ap.add_argument("--image", default="env-server:dev", help="the env-server image (default: %(default)s)")
    ap.add_argument(
        "--client-image",
        default="local/debian:bookworm-slim",
        help="the image the client binary runs in (default: %(default)s)",
    )
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default: %(default)s)")
    ap.add_argument("--single-steps", type=int, default=15_000, help="timed steps of (a) and of (b), over the rounds")
    ap.add_argument("--num-envs", type=int, default=16, help="actors of the fleet runs (default: %(default)s)")
    ap.add_argument("--replicas", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--mujoco-env", default="Reacher-v5", choices=["Reacher-v5", "dm_control/reacher/easy"])
    ap.add_argument("--cartpole-steps", type=int, default=4_500, help="lockstep steps over the rounds")
    ap.add_argument("--mujoco-steps", type=int, default=1_500, help="lockstep steps over the rounds")
    ap.add_argument("--quick", action="store_true", help="a smoke run with few steps (numbers not meaningful)")
    ap.add_argument("--no-build", action="store_true", help="do not run cargo build (expect the example built)")
    ap.add_argument("--out", type=Path, default=OUT_MD)
    ap.add_argument("--json", type=Path, default=OUT_JSON)
    doc_sections.add_from_json(ap)
    ap.add_argument("--log-dir", type=Path, default=ROOT / "target" / "bench-logs" / "fleet")
    a = ap.parse_args(argv)
    if a.from_json:
        r = doc_sections.read_results(a.from_json, a.json)
        write_markdown(r, a.out, a.json)
        log(f"wrote {a.out} from {a.from_json}")
        return 0
    if a.quick:
        a.rounds, a.single_steps, a.cartpole_steps, a.mujoco_steps = 2, 600, 100, 40
    if 1 not in a.replicas:
        ap.error("--replicas needs 1: the scaling is against one replica")
    a.replicas = sorted(set(a.replicas))
    a.envs = ["CartPole-v1", a.mujoco_env]
    a.fleet_steps = {"CartPole-v1": a.cartpole_steps, a.mujoco_env: a.mujoco_steps}

    t_start = time.monotonic()
    if not a.no_build:
        log("building the client: cargo build --release -p protocol --example bench_client")
        subprocess.run(
            ["cargo", "build", "--release", "-q", "-p", "protocol", "--example", "bench_client"], cwd=ROOT, check=True
        )
    os.environ["ENV_SERVER_TOKEN"] = secrets.token_urlsafe(24)  # this run's; see Fleet
    r: dict = {
        "machine": machine_info(a),
        "argv": argv,
        "notes": [],
        "rounds": {},
        "config": {
            "image": a.image,
            "client_image": a.client_image,
            "rounds": a.rounds,
            "single_steps": a.single_steps,
            "num_envs": a.num_envs,
            "replicas": a.replicas,
            "envs": a.envs,
            "fleet_steps": a.fleet_steps,
        },
    }
    with Fleet(a.image, a.client_image, max(a.replicas), a.log_dir) as fleet:
        r["machine"]["image_versions"] = fleet.versions()
        measure(fleet, a, r)
    summarize(r)
    r["machine"]["loadavg_end"] = machine.loadavg()
    r["elapsed_s"] = round(time.monotonic() - t_start, 1)
    if a.quick:
        r["notes"].append("--quick run: too few steps for meaningful numbers.")
    doc_sections.write_results(r, a.json)
    write_markdown(r, a.out, a.json)
    log(f"wrote {a.out} and {a.json} in {r['elapsed_s']} s")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        log("interrupted")
        sys.exit(130)
