"""The secure swarm under docker compose: a compose file with one service per role and per searcher.

``mts security compose DIR --file FILE`` writes it from a credentials folder made by
``mts security init DIR``. Every container gets only its own credentials, each file mounted
read-only on its own: the CA's certificate (never ``ca.key``), the folder's manifest, and its
role's certificate and key. So searcher ``i`` can prove only that it is searcher ``i``, and the
server's access rules let it publish only its own keys. The environment knobs are those of
``docker/compose.yaml`` (``MTS_OUT``, ``MTS_SEED``, ``MTS_SET``, ``MTS_RUN_ID``,
``MTS_RECORD_ARGS``, ``MTS_IMAGE``); the team size is the folder's.
"""

from __future__ import annotations

import json
from pathlib import Path

from common.net import security

PORT = 7447


def _quote(text: str) -> str:
    return json.dumps(text)  # a JSON string is a YAML double-quoted scalar


def compose_text(directory: Path) -> str:
    """The compose file (YAML text) of the secure swarm of the credentials in ``directory``."""
    directory = Path(directory).resolve()
    ids = security.searcher_ids(directory)
    for role, node_id in [("server", None), ("target", None), *(("searcher", i) for i in ids)]:
        security.zenoh_options(directory, role=role, node_id=node_id)  # every role's files are there
    run_id = '"${MTS_RUN_ID:-compose}"'
    record = "${MTS_RECORD_ARGS---record /out}"
    lines = [
        "# The secure swarm under docker compose, written by `mts security compose` from",
        f"# {directory}: TLS with a certificate per role, the server's access rules.",
        "#   MTS_OUT=$PWD/runs/secure docker-compose -f THIS_FILE up --abort-on-container-exit --exit-code-from server",
        'version: "3.7"',
        "",
        "services:",
    ]

    def service(name: str, identity: str, command: str, *, after_server: bool) -> None:
        lines.extend([
            f"  {name}:",
            "    image: ${MTS_IMAGE:-mts:local}",
            "    environment:",
            "      MTS_CACHE_DIR: /cache",
            "    volumes:",
            "      - mts-cache:/cache",
            "      - ${MTS_OUT:-./runs/compose}:/out",
        ])
        for file in ("ca.pem", security.MANIFEST, f"{identity}.pem", f"{identity}.key"):
            lines.append(f"      - {_quote(f'{directory / file}:/secure/{file}:ro')}")
        if after_server:
            lines.append("    depends_on: [server]")
        lines.extend(["    command:", "      - sh", "      - -c", f"      - {_quote(command)}"])

    service("server", "server",
            f"exec mts-server --run-id {run_id} --listen tls/0.0.0.0:{PORT} --out /out --secure /secure "
            f'--seed "${{MTS_SEED:-0}}" --set searchers.count={len(ids)} ${{MTS_SET:-}} {record}', after_server=False)
    service("target", "target",
            f"exec mts-target --run-id {run_id} --connect tls/server:{PORT} --secure /secure {record}",
            after_server=True)
    for i in ids:
        service(f"searcher-{i}", security.identity("searcher", i),
                f"exec mts-searcher --run-id {run_id} --id {i} --connect tls/server:{PORT} --secure /secure {record}",
                after_server=True)
    lines.extend(["", "volumes:", "  mts-cache:", ""])
    return "\n".join(lines)
