"""Secure mode (docs/secure-mode.md, "Secure mode"): TLS between processes, a certificate per role, zenoh access control.

``mts security init DIR`` writes a credentials folder:

- ``ca.pem`` / ``ca.key``: the run's own certificate authority (keep ``ca.key`` secret; it
  is needed only to make more credentials, as ``mts security add DIR --searchers N`` does);
- ``server.pem``, ``target.pem``, ``searcher-<id>.pem`` (each with its ``.key``): one
  certificate per role, signed by the CA, whose common name is the role's identity;
  every certificate names the hosts the server may be reached at (``localhost``,
  ``127.0.0.1``, ``server`` for docker compose, and each ``--host``);
- ``security.json``: the searcher ids and hosts it was made for.

With ``--secure DIR`` the server's router listens on TLS with mutual authentication
(a process without a certificate of this CA cannot connect) and holds the access
control rules; every other role is a zenoh *client* of it (zenoh enforces the rules
on the node that holds them, so in secure mode the roles do not link to each other
directly). The rules deny by default and bind every key to one identity (docs/secure-mode.md,
"Keys and rights"): searcher ``i`` puts only its own coverage, into any neighbour's mailbox
(``searcher/<i>/coverage/*``), and ``searcher/<i>/report``, reads only its own belief
window (``server/belief/searcher/<i>``) and mailbox (``searcher/*/coverage/<i>``), queries
only its own join key (``control/join/searcher/<i>``) and sense key (``target/sense/<i>``),
and declares only ``alive/searcher/<i>``; the target puts only ``target/truth``, reads only
``server/belief/target``, queries only ``control/join/target``, answers only ``target/sense/*``
and declares only ``alive/target/0``; every member may subscribe to the stop and watch
liveliness. The router matches by inclusion: a wildcard that reaches beyond an identity's
own keys is refused. Recovery asks follow the same lines:
searcher ``i`` answers asks only on its own report and coverage keys and asks only for
its own belief and into its own mailbox, and the target asks only for its own belief. The server is the router: its own
publications are local. Keys are matched for any run id (``mts/v2/*/...``).
"""

from __future__ import annotations

import datetime
import ipaddress
import json
from pathlib import Path
from typing import Any

from common.contract.hostsfile import check_host_name
from common.errors import ConfigError

MANIFEST = "security.json"
DEFAULT_HOSTS = ("localhost", "127.0.0.1", "server")  # "server": the router's name under docker compose
VALID_DAYS = 365
_ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                 "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]
_ROOT = "mts/v2/*"


def identity(role: str, node_id: int | None = None, *, name: str = "") -> str:
    """A role's certificate common name: ``server``, ``target``, ``searcher-<id>`` or ``router-<name>`` (a host's
    router, ``mts router --name NAME``)."""
    if role == "router":
        return f"router-{check_host_name(name)}"
    return f"searcher-{int(node_id)}" if role == "searcher" else role


def _crypto():
    try:
        from cryptography import x509  # lazy: only mts security needs it
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
    except ImportError:
        raise ConfigError("mts security needs the cryptography package: pip install 'mts[security]'") from None
    return x509, hashes, serialization, ec, ExtendedKeyUsageOID, NameOID


def _check_ids(searcher_ids: list[int]) -> None:
    if not searcher_ids or any(i < 0 for i in searcher_ids) or len(set(searcher_ids)) != len(searcher_ids):
        raise ConfigError(f"invalid searcher ids {searcher_ids}: distinct integers >= 0, at least one")


class _Authority:
    """The folder's CA: makes it (``key`` None) or loads ``ca.pem`` / ``ca.key``; issues role certificates."""

    def __init__(self, directory: Path, *, create: bool):
        self.x509, self.hashes, self.serialization, self.ec, self.usage_oid, self.name_oid = _crypto()
        self.directory = directory
        self.written: list[Path] = []
        now = datetime.datetime.now(datetime.UTC)
        self.start, self.end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=VALID_DAYS)
        x509 = self.x509
        if create:
            self.key = self.ec.generate_private_key(self.ec.SECP256R1())
            self.cert = (
                x509.CertificateBuilder().subject_name(self._subject("mts-ca")).issuer_name(self._subject("mts-ca"))
                .public_key(self.key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(self.start).not_valid_after(self.end)
                .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                             content_commitment=False, key_encipherment=False,
                                             data_encipherment=False, key_agreement=False, encipher_only=False,
                                             decipher_only=False), critical=True)
                .sign(self.key, self.hashes.SHA256()))
            self._save("ca", self.key, self.cert)
        else:
            try:
                self.cert = x509.load_pem_x509_certificate((directory / "ca.pem").read_bytes())
                self.key = self.serialization.load_pem_private_key((directory / "ca.key").read_bytes(), None)
            except (OSError, ValueError) as exc:
                raise ConfigError(f"{directory}: cannot read its CA (ca.pem and ca.key): {exc}") from None

    def _subject(self, common_name: str):
        oid = self.name_oid
        return self.x509.Name([self.x509.NameAttribute(oid.ORGANIZATION_NAME, "mts"),
                               self.x509.NameAttribute(oid.COMMON_NAME, common_name)])

    def _save(self, stem: str, key, cert) -> None:
        key_path, cert_path = self.directory / f"{stem}.key", self.directory / f"{stem}.pem"
        key_path.write_bytes(key.private_bytes(self.serialization.Encoding.PEM,
                                               self.serialization.PrivateFormat.PKCS8,
                                               self.serialization.NoEncryption()))
        key_path.chmod(0o600)
        cert_path.write_bytes(cert.public_bytes(self.serialization.Encoding.PEM))
        self.written.extend([cert_path, key_path])

    def alt_names(self, hosts: list[str]) -> list:
        x509, names = self.x509, []
        for host in hosts:
            try:
                name = x509.IPAddress(ipaddress.ip_address(host.strip("[]")))
            except ValueError:
                if not host or any(c.isspace() or c in "/:" for c in host):
                    raise ConfigError(f"invalid --host {host!r}: a host name or an IP address") from None
                name = x509.DNSName(host)
            if name not in names:
                names.append(name)
        return names

    def issue(self, common_name: str, names: list) -> None:
        x509, key = self.x509, self.ec.generate_private_key(self.ec.SECP256R1())
        usage = x509.ExtendedKeyUsage([self.usage_oid.SERVER_AUTH, self.usage_oid.CLIENT_AUTH])
        cert = (x509.CertificateBuilder().subject_name(self._subject(common_name)).issuer_name(self.cert.subject)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(self.start).not_valid_after(self.end)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.SubjectAlternativeName(names), critical=False)
                .add_extension(usage, critical=False)
                .sign(self.key, self.hashes.SHA256()))
        self._save(common_name, key, cert)

    def write_manifest(self, searcher_ids: list[int], names: list, routers: list[str] = ()) -> None:
        manifest = self.directory / MANIFEST
        manifest.write_text(json.dumps({"version": 1, "searchers": sorted(searcher_ids),
                                        "hosts": [str(n.value) for n in names], "routers": sorted(routers)},
                                       indent=1) + "\n", encoding="utf-8")
        self.written.append(manifest)


def init(directory: Path, *, searcher_ids: list[int], hosts: list[str], routers: list[str] = ()) -> list[Path]:
    """Write the credentials folder (see the module docstring); the files written.

    Refuses a folder that already holds credentials: new keys would silently lock out
    the processes that use the old ones (:func:`add_searchers` extends a folder).
    """
    _check_ids(searcher_ids)
    if (directory / "ca.pem").exists() or (directory / MANIFEST).exists():
        raise ConfigError(f"{directory} already holds credentials: make new ones in an empty folder, "
                          f"or add searchers with mts security add")
    directory.mkdir(parents=True, exist_ok=True)
    authority = _Authority(directory, create=True)
    names = authority.alt_names([*DEFAULT_HOSTS, *hosts])
    routers = sorted({check_host_name(r) for r in routers})
    for common_name in ["server", "target", *(identity("searcher", i) for i in sorted(searcher_ids)),
                        *(identity("router", name=r) for r in routers)]:
        authority.issue(common_name, names)
    authority.write_manifest(searcher_ids, names, routers)
    return authority.written


def add_searchers(directory: Path, *, searcher_ids: list[int], routers: list[str] = ()) -> list[Path]:
    """Issue, with the folder's own CA, the credentials of those of ``searcher_ids`` (and of the host
    ``routers``) it lacks (for the hosts it was made for) and add them to its manifest; the files written.
    The server and the routers read the manifest when they start: restart them to let the new ones in."""
    _check_ids(searcher_ids)
    manifest = _manifest(directory)
    known, known_routers = manifest["searchers"], manifest["routers"]
    authority = _Authority(directory, create=False)
    names = authority.alt_names(manifest["hosts"])
    for sid in sorted(set(searcher_ids) - set(known)):
        authority.issue(identity("searcher", sid), names)
    for router in sorted({check_host_name(r) for r in routers} - set(known_routers)):
        authority.issue(identity("router", name=router), names)
    authority.write_manifest(sorted(set(known) | set(searcher_ids)), names, sorted(set(known_routers) | set(routers)))
    return authority.written


def searcher_ids(directory: str | Path) -> list[int]:
    """The searcher ids the credentials folder was made for (its manifest's)."""
    return _manifest(Path(directory), f"--secure {directory}")["searchers"]


def _manifest(directory: Path, label: str = "") -> dict:
    """The folder's manifest (``label``: how the folder was named to the user, for errors)."""
    label = label or str(directory)
    path = directory / MANIFEST
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
        ids = [int(i) for i in manifest["searchers"]]
        hosts = [str(h) for h in manifest.get("hosts", DEFAULT_HOSTS)]
        routers = [check_host_name(str(r)) for r in manifest.get("routers", [])]
    except FileNotFoundError:
        raise ConfigError(f"{label}: no {MANIFEST} (make the folder with mts security init)") from None
    except (OSError, ValueError, KeyError, TypeError, ConfigError) as exc:
        raise ConfigError(f"{label}: unreadable {MANIFEST}: {exc}") from None
    return {"searchers": ids, "hosts": hosts, "routers": routers}


def _allow(rule_id: str, messages: list[str], *keys: str, flow: str = "ingress") -> dict:
    """One allow rule: ``messages`` on ``flow`` for the key expressions ``keys`` (under ``mts/v2/<any run>/``)."""
    return {"id": rule_id, "flows": [flow], "permission": "allow", "messages": messages,
            "key_exprs": [f"{_ROOT}/{key}" for key in keys]}


def access_control(searcher_ids: list[int], routers: list[str] = ()) -> dict:
    """A router's zenoh ``access_control`` config: deny by default, each identity its own keys; the server and
    the host ``routers`` of a mesh pass everything (each router enforces the rules on the clients linked to it,
    so what reaches it from another router was let in there: docs/secure-mode.md, "Many hosts")."""
    rules = [
        _allow("mesh", _ALL_MESSAGES, "**"),
        _allow("deliver", _ALL_MESSAGES, "**", flow="egress"),  # the router forwards what it let in
        _allow("member", ["declare_subscriber"], "control/stop"),
        _allow("watch_alive", ["declare_liveliness_subscriber", "liveliness_query"], "alive/**"),
        _allow("target_join", ["query"], "control/join/target"),
        _allow("target_put", ["put"], "target/truth"),
        _allow("target_belief", ["declare_subscriber"], "server/belief/target"),
        _allow("target_asks", ["query"], "server/belief/target"),  # recovery: its belief again
        _allow("target_answer", ["declare_queryable", "reply"], "target/sense/*"),
        _allow("target_alive", ["liveliness_token"], "alive/target/0"),
    ]
    common = ["deliver", "member", "watch_alive"]
    mesh = [identity("server"), *(identity("router", name=r) for r in routers)]
    subjects = [{"id": "target", "cert_common_names": [identity("target")]},
                {"id": "mesh", "cert_common_names": mesh}]
    policies = [{"rules": [*common, "target_join", "target_put", "target_belief", "target_asks", "target_answer",
                           "target_alive"],
                 "subjects": ["target"]},
                {"rules": ["deliver", "mesh"], "subjects": ["mesh"]}]
    for sid in searcher_ids:
        name = identity("searcher", sid)
        # its own join key and its own sense key: no certificate may ask as another identity
        rules.append(_allow(f"{name}_queries", ["query"], f"control/join/searcher/{sid}", f"target/sense/{sid}"))
        rules.append(_allow(f"{name}_own", ["put"], f"searcher/{sid}/coverage/*", f"searcher/{sid}/report"))
        rules.append(_allow(f"{name}_reads", ["declare_subscriber"], f"server/belief/searcher/{sid}",
                            f"searcher/*/coverage/{sid}"))
        rules.append(_allow(f"{name}_alive", ["liveliness_token"], f"alive/searcher/{sid}"))
        # recovery: it answers asks for its own report and coverage, and asks for its own belief and mailbox
        rules.append(_allow(f"{name}_answers", ["declare_queryable", "reply"], f"searcher/{sid}/report",
                            f"searcher/{sid}/coverage/*"))
        rules.append(_allow(f"{name}_asks", ["query"], f"server/belief/searcher/{sid}", f"searcher/*/coverage/{sid}"))
        subjects.append({"id": name, "cert_common_names": [name]})
        policies.append({"rules": [*common, f"{name}_queries", f"{name}_own", f"{name}_reads", f"{name}_alive",
                                   f"{name}_answers", f"{name}_asks"],
                         "subjects": [name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def zenoh_options(directory: str | Path, *, role: str, node_id: int | None = None, name: str = "") -> dict[str, Any]:
    """The zenoh config entries of ``role`` in secure mode (key -> value, for ``insert_json5``); a router
    (the server, or a host's ``router`` of ``name``) listens and connects with its certificate and holds the rules.

    :class:`ConfigError` naming the file when the folder lacks this role's credentials.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise ConfigError(f"--secure {directory}: not a folder (make one with mts security init)")
    if role == "searcher" and node_id is None:
        raise ConfigError("--secure needs the searcher's --id: its certificate is that id's")
    manifest = _manifest(directory, f"--secure {directory}")
    name = identity(role, node_id, name=name)
    for path in (directory / "ca.pem", directory / f"{name}.pem", directory / f"{name}.key"):
        if not path.is_file():
            raise ConfigError(f"--secure {directory}: no credentials for {name} ({path.name} is missing; "
                              + (f"mts security init --router NAME makes them for routers {manifest['routers']})"
                                 if role == "router" else
                                 f"mts security init makes them for searchers {manifest['searchers']})"))
    tls = "transport/link/tls/"
    options: dict[str, Any] = {f"{tls}root_ca_certificate": str(directory / "ca.pem"), f"{tls}enable_mtls": True}
    options[f"{tls}connect_certificate"] = str(directory / f"{name}.pem")
    options[f"{tls}connect_private_key"] = str(directory / f"{name}.key")
    if role in ("server", "router"):
        options[f"{tls}listen_certificate"] = str(directory / f"{name}.pem")
        options[f"{tls}listen_private_key"] = str(directory / f"{name}.key")
        options["access_control"] = access_control(manifest["searchers"], manifest["routers"])
    return options


def secure_endpoint(endpoint: str) -> str:
    """``tcp/HOST:PORT`` -> ``tls/HOST:PORT`` (secure mode speaks TLS only); ``tls/...`` unchanged."""
    proto, sep, address = endpoint.partition("/")
    if proto == "tls" and sep:
        return endpoint
    if proto == "tcp" and sep:
        return f"tls/{address}"
    raise ConfigError(f"invalid endpoint {endpoint!r} in secure mode: tcp/HOST:PORT or tls/HOST:PORT")
