"""The compose files mts writes (one generator): the secure swarm and ``mts compose``'s swarm.

Both have one service per role and per searcher, built by :func:`service` and written by
:func:`yaml_text`.

- ``mts security compose DIR --file FILE`` (:func:`compose_text`): the secure swarm of a credentials
  folder made by ``mts security init DIR``. Every container gets only its own credentials, each file
  mounted read-only on its own: the CA's certificate (never ``ca.key``), the folder's manifest, and its
  role's certificate and key. So searcher ``i`` can prove only that it is searcher ``i``, and the
  server's access rules let it publish only its own keys. The environment knobs are those of
  ``docker/compose.yaml`` (``MTS_OUT``, ``MTS_SEED``, ``MTS_SET``, ``MTS_RUN_ID``, ``MTS_RECORD_ARGS``,
  ``MTS_IMAGE``); the team size is the folder's.
- ``mts compose`` (:func:`swarm_text` of a :class:`Swarm`): each searcher with its fixed ``--id``, so each
  has its own checkpoint; every role with ``--checkpoint /state/<role>[-<id>].json`` on the project's
  named volume ``state`` and a start command that adds ``--resume`` when that file exists, so a container
  started again resumes its run; fixed addresses on the project's network (a container cut off is
  connected again with its own). The members wait for a server that went away (``--wait-server-s``), the
  server for a target that did (``--wait-target-s``); ``restart: "no"``: mts compose starts a killed
  container again itself (:mod:`common.runtime.compose_faults`).
"""

from __future__ import annotations

import ipaddress
import json
import shlex
from dataclasses import dataclass
from pathlib import Path

from common.contract.faultsfile import service_names
from common.contract.hostsfile import Hosts
from common.net import security

PORT = 7447


# ---------------------------------------------------------------- the generator
def service(*, image: str, volumes: list[str], command: str, after: str | None, container_name: str | None = None,
            restart: str | None = None, environment: dict | None = None, networks: dict | None = None,
            ports: list[str] | None = None) -> dict:
    """One service of a swarm: a role's container from ``image``, running ``sh -c command``, started after the
    service ``after`` (the server, or a host's router)."""
    doc = {"image": image, "container_name": container_name, "restart": restart,
           "environment": {"MTS_CACHE_DIR": "/cache", **(environment or {})}, "volumes": volumes,
           "networks": networks, "ports": ports, "depends_on": [after] if after else None,
           "command": ["sh", "-c", command]}
    return {key: value for key, value in doc.items() if value is not None and value != []}


def _scalar(value, *, interpolate: bool) -> str:
    if value is None:
        return ""
    if isinstance(value, int):
        return str(value)
    text = str(value) if interpolate else str(value).replace("$", "$$")  # $$: no interpolation by compose
    return json.dumps(text)  # a JSON string is a YAML double-quoted scalar


def _lines(value, indent: int, *, interpolate: bool) -> list[str]:
    pad = " " * indent
    out = []
    if isinstance(value, dict):
        for key, item in value.items():
            if isinstance(item, (dict, list)) and item:
                out += [f"{pad}{key}:", *_lines(item, indent + 2, interpolate=interpolate)]
            else:
                out.append(f"{pad}{key}: {_scalar(item, interpolate=interpolate)}".rstrip())
        return out
    for item in value:
        if isinstance(item, dict):
            first, *rest = _lines(item, indent + 2, interpolate=interpolate)
            out += [f"{pad}- {first.lstrip()}", *rest]
        else:
            out.append(f"{pad}- {_scalar(item, interpolate=interpolate)}")
    return out


def yaml_text(doc: dict, *, comments: list[str], interpolate: bool) -> str:
    """``doc`` (tables, lists, strings, integers) as a compose file, after ``comments``. With
    ``interpolate``, compose replaces ``${...}`` in it; without, every ``$`` is escaped."""
    lines = [f"# {c}" for c in comments]
    for key, value in doc.items():
        lines += _lines({key: value}, 0, interpolate=interpolate) + [""]
    return "\n".join(lines)


# ---------------------------------------------------------------- the secure swarm
def compose_text(directory: Path) -> str:
    """The compose file (YAML text) of the secure swarm of the credentials in ``directory``."""
    directory = Path(directory).resolve()
    ids = security.searcher_ids(directory)
    for role, node_id in [("server", None), ("target", None), *(("searcher", i) for i in ids)]:
        security.zenoh_options(directory, role=role, node_id=node_id)  # every role's files are there
    run_id = '"${MTS_RUN_ID:-compose}"'
    record = "${MTS_RECORD_ARGS---record /out}"

    def secure(identity: str, command: str, *, after_server: bool) -> dict:
        files = [f"{directory / file}:/secure/{file}:ro"
                 for file in ("ca.pem", security.MANIFEST, f"{identity}.pem", f"{identity}.key")]
        return service(image="${MTS_IMAGE:-mts:local}", volumes=["mts-cache:/cache", "${MTS_OUT:-./runs/compose}:/out",
                                                                  *files],
                       command=command, after="server" if after_server else None)

    services = {
        "server": secure("server", f"exec mts-server --run-id {run_id} --listen tls/0.0.0.0:{PORT} --out /out "
                                   f'--secure /secure --seed "${{MTS_SEED:-0}}" --set searchers.count={len(ids)} '
                                   f"${{MTS_SET:-}} {record}", after_server=False),
        "target": secure("target", f"exec mts-target --run-id {run_id} --connect tls/server:{PORT} --secure /secure "
                                   f"{record}", after_server=True),
        **{f"searcher-{i}": secure(security.identity("searcher", i),
                                   f"exec mts-searcher --run-id {run_id} --id {i} --connect tls/server:{PORT} "
                                   f"--secure /secure {record}", after_server=True) for i in ids},
    }
    comments = ["The secure swarm under docker compose, written by `mts security compose` from",
                f"{directory}: TLS with a certificate per role, the server's access rules.",
                "  MTS_OUT=$PWD/runs/secure docker-compose -f THIS_FILE up --abort-on-container-exit "
                "--exit-code-from server"]
    return yaml_text({"version": "3.7", "services": services, "volumes": {"mts-cache": None}}, comments=comments,
                     interpolate=True)


# ---------------------------------------------------------------- mts compose's swarm
@dataclass
class Swarm:
    """What the compose file of one ``mts compose`` run is made of."""

    project: str
    image: str
    out: Path  # the host folder mounted at /out: trace.jsonl, summary.json, logs/
    tables: Path  # the host's Phase 1 tables, mounted at /cache/targets (trained there before the run)
    run_id: str
    searcher_ids: list[int]
    server_args: list[str]  # --config /config.toml, --set ..., --seed ...
    config_file: Path | None = None  # mounted read-only at /config.toml
    messages_file: Path | None = None  # mounted read-only at /faults.toml (the roles' message faults)
    wait_server_s: float = 0.0
    wait_target_s: float = 0.0
    record: bool = False  # every role records its part of the run's Rerun recording into /out/recording/
    plugins: tuple[Path, ...] = ()  # wheels of policy packages each container installs before its role
    log_level: str = "info"  # every role's --log-level
    subnet: str = "10.200.0.0/24"  # the project network's: every container has a fixed address in it (up() picks it)
    hosts: Hosts | None = None  # across hosts (hosts_texts): mts run --hosts's hosts file

    @property
    def network(self) -> str:
        return f"{self.project}-net"

    def container(self, service: str) -> str:
        return f"{self.project}-{service}"

    def address(self, service: str) -> str:
        """The fixed IPv4 address of ``service`` (``.10`` on: the server, the target, the searchers)."""
        net = ipaddress.ip_network(self.subnet)
        return str(net.network_address + 10 + service_names(self.searcher_ids).index(service))


def role_command(argv: list[str], checkpoint: str) -> str:
    """The container's start command: ``argv`` plus ``--resume`` if its checkpoint file is already there
    (a container started again after a kill), ``exec``'ed so the role is the container's process 1."""
    cmd = " ".join(shlex.quote(a) for a in argv)
    return f'set -- {cmd}; if [ -f {shlex.quote(checkpoint)} ]; then exec "$@" --resume; else exec "$@"; fi'


def plugin_install(wheels: tuple[Path, ...]) -> str:
    """The start command's prefix that installs the plug-in policies' wheels mounted at ``/plugins``
    (docs/policies.md), offline, into the image's environment."""
    if not wheels:
        return ""
    return f"pip install --quiet --no-deps --no-index {' '.join(shlex.quote(f'/plugins/{w.name}') for w in wheels)} && "


def role_argvs(swarm: Swarm, *, router: str = "server") -> dict[str, list[str]]:
    """Each service's role command line (without ``--resume``). Across hosts (``router`` is then a host's
    ``router`` service) the members are clients of their host's router (docs/hosts.md, "The mesh")."""
    faults = ["--faults", "/faults.toml"] if swarm.messages_file is not None else []

    def common(stem: str) -> list[str]:
        return ["--run-id", swarm.run_id, "--log-level", swarm.log_level, "--checkpoint", f"/state/{stem}.json",
                "--stats", f"/out/logs/{stem}.stats.json", *faults, *(["--record", "/out"] if swarm.record else [])]

    member = ["--connect", f"tcp/{router}:{PORT}", "--wait-server-s", f"{swarm.wait_server_s:g}",
              *(["--link", "client"] if swarm.hosts is not None else [])]
    argvs = {
        "server": ["mts-server", *common("server"), "--listen", f"tcp/0.0.0.0:{PORT}", "--out", "/out", "--status",
                   "--wait-target-s", f"{swarm.wait_target_s:g}", *swarm.server_args],
        "target": ["mts-target", *common("target"), *member],
    }
    for i in swarm.searcher_ids:
        argvs[f"searcher-{i}"] = ["mts-searcher", *common(f"searcher-{i}"), "--id", str(i), *member]
    return argvs


def swarm_text(swarm: Swarm) -> str:
    """The compose file (YAML text) of ``mts compose``'s swarm, one service per role and per searcher."""
    mounts = [f"{swarm.out}:/out", f"{swarm.tables}:/cache/targets", "state:/state"]
    if swarm.config_file is not None:
        mounts.append(f"{swarm.config_file}:/config.toml:ro")
    if swarm.messages_file is not None:
        mounts.append(f"{swarm.messages_file}:/faults.toml:ro")
    mounts += [f"{path}:/plugins/{path.name}:ro" for path in swarm.plugins]
    services = {
        name: service(image=swarm.image, container_name=swarm.container(name), restart="no",
                      environment={"PYTHONUNBUFFERED": "1"}, volumes=mounts,
                      networks={"mts": {"ipv4_address": swarm.address(name)}},
                      command=plugin_install(swarm.plugins) + role_command(argv, f"/state/{name}.json"),
                      after=None if name == "server" else "server")
        for name, argv in role_argvs(swarm).items()
    }
    doc = {"version": "3.7", "services": services,
           "networks": {"mts": {"name": swarm.network, "ipam": {"config": [{"subnet": swarm.subnet}]}}},
           "volumes": {"state": None}}
    comments = ["The swarm under docker compose for container faults, written by `mts compose` (one service per",
                "searcher, checkpoints on the volume `state`, a start command that resumes from them)."]
    return yaml_text(doc, comments=comments, interpolate=False)


# ---------------------------------------------------------------- across hosts
def hosts_texts(swarm: Swarm) -> dict[str, str]:
    """The compose file (YAML text) of each host of ``swarm.hosts`` (the hosts file of ``mts run --hosts``), by host
    name (docs/hosts.md, "Compose across hosts"). The server's host runs the server, whose session is that host's
    router; every other host runs ``mts router``, linked to the server and to the routers of the hosts before it.
    Each host's roles are clients of its router. Each file publishes its router's port, that of the host's
    ``listen`` endpoint, so the files run on real machines as they are: only those endpoints name the machines."""
    hosts = swarm.hosts
    if hosts is None:
        raise ValueError("hosts_texts needs a swarm with hosts")
    mounts = [f"{swarm.out}:/out", "state:/state"]
    texts = {}
    for host in hosts.hosts:
        router = "server" if host.server else "router"
        argvs = role_argvs(swarm, router=router)
        names = [*(["server"] if host.server else []), *(["target"] if host.target else []),
                 *(f"searcher-{i}" for i in host.searchers)]
        port = [f"{host.listen.rpartition(':')[2]}:{PORT}"]

        def role(name: str, argv: list[str], *, host=host, router: str = router, port=port) -> dict:
            volumes = mounts + ([f"{swarm.tables}:/cache/targets"] if name in ("server", "target") else [])
            return service(image=swarm.image, container_name=f"{swarm.project}-{host.name}-{name}", restart="no",
                           environment={"PYTHONUNBUFFERED": "1"}, volumes=volumes,
                           ports=port if name == "server" else None,
                           command=role_command(argv, f"/state/{name}.json"), after=None if name == router else router)

        services = {}
        if not host.server:
            peers = [hosts.server, *hosts.routers[:hosts.routers.index(host)]]
            argv = ["mts", "router", "--name", host.name, "--listen", f"tcp/0.0.0.0:{PORT}", "--log-level",
                    swarm.log_level, *(item for peer in peers for item in ("--connect", peer.listen))]
            services["router"] = service(image=swarm.image, container_name=f"{swarm.project}-{host.name}-router",
                                         restart="no", volumes=[], ports=port,
                                         command="exec " + " ".join(shlex.quote(a) for a in argv), after=None)
        services.update({name: role(name, argvs[name]) for name in names})
        comments = [f"Host {host.name} of the swarm across hosts, written by `mts compose --hosts` (run id "
                    f"{swarm.run_id}).",
                    f"On that machine: docker-compose -p {swarm.project}-{host.name} -f THIS_FILE up"]
        texts[host.name] = yaml_text({"version": "3.7", "services": services, "volumes": {"state": None}},
                                     comments=comments, interpolate=False)
    return texts
