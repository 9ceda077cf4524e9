"""Secure mode for real: ``mts security init``, a TLS run equal to the sim, and intruders refused.

The intruders are real processes and sessions: a client without a certificate, one whose
certificate is from another CA, and one holding a real searcher's certificate that poses as
another searcher. The same impostor against an open run changes the run (the control), so
its having no effect in secure mode is the access control's doing.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh
from cryptography import x509

from common.cli.sim import run_sim
from common.contract import configfile
from common.contract.messages import MAX_COPIES
from common.contract.trace import step_lines
from common.errors import ConfigError, RunError
from common.net import security
from common.net.session import open_session

from .conftest import FAST_TRAINING, RUN_TIMEOUT_S, Procs, free_port, mts, role, set_args, wait_for

pytestmark = pytest.mark.integration

ASSIGNMENTS = ("grid=[6,6]", "searchers.count=3", "max_steps=25", "alpha=1e-6")
SPOOFER = Path(__file__).with_name("spoofer.py")
INSIDER = Path(__file__).with_name("insider.py")


@pytest.fixture(scope="module")
def credentials(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("secure") / "credentials"
    proc = subprocess.run(mts("security", "init", str(folder), "--searchers", "3", "--host", "search.lan"),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert f"mts run --secure {folder}" in proc.stdout
    return folder


def _sim_lines(out: Path, seed: int) -> list[str]:
    out.mkdir()
    run_sim(configfile.load(None, overrides=[*FAST_TRAINING, *ASSIGNMENTS], seed=seed), out)
    return step_lines(out / "trace.jsonl")


def test_init_writes_a_ca_and_one_certificate_per_role(credentials):
    ca = x509.load_pem_x509_certificate((credentials / "ca.pem").read_bytes())
    for name in ("server", "target", "searcher-0", "searcher-1", "searcher-2"):
        cert = x509.load_pem_x509_certificate((credentials / f"{name}.pem").read_bytes())
        cert.verify_directly_issued_by(ca)
        assert cert.subject.get_attributes_for_oid(x509.oid.NameOID.COMMON_NAME)[0].value == name
        sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert {"localhost", "server", "search.lan"} <= set(sans.get_values_for_type(x509.DNSName))
        assert "127.0.0.1" in {str(a) for a in sans.get_values_for_type(x509.IPAddress)}
        assert (credentials / f"{name}.key").stat().st_mode & 0o777 == 0o600
    assert json.loads((credentials / "security.json").read_text())["searchers"] == [0, 1, 2]
    again = subprocess.run(mts("security", "init", str(credentials)), capture_output=True, text=True, timeout=120)
    assert again.returncode == 2
    assert again.stderr.strip().splitlines() == [
        f"mts security: {credentials} already holds credentials: make new ones in an empty folder, "
        "or add searchers with mts security add"]


def test_add_extends_a_folder_with_its_own_ca_and_a_bigger_team_runs(tmp_path):
    folder = tmp_path / "grow"
    security.init(folder, searcher_ids=[0, 1], hosts=["search.lan"])
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    proc = subprocess.run(mts("security", "add", str(folder), "--searchers", "3"), capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    ca = x509.load_pem_x509_certificate((folder / "ca.pem").read_bytes())
    new = x509.load_pem_x509_certificate((folder / "searcher-2.pem").read_bytes())
    new.verify_directly_issued_by(ca)  # the folder's own CA, not a new one
    assert "search.lan" in new.extensions.get_extension_for_class(x509.SubjectAlternativeName).value \
        .get_values_for_type(x509.DNSName)
    assert json.loads((folder / "security.json").read_text())["searchers"] == [0, 1, 2]
    for name, data in before.items():  # the credentials in use stay as they were
        if name != "security.json":
            assert (folder / name).read_bytes() == data, name
    out = tmp_path / "run"
    run = subprocess.run(mts("run", "--quiet", "--no-record", "--out", str(out), "--seed", "3", "--secure", str(folder),
                             *set_args(*ASSIGNMENTS)), capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert run.returncode == 0, run.stderr
    assert step_lines(out / "trace.jsonl") == _sim_lines(tmp_path / "sim", 3)
    missing = subprocess.run(mts("security", "add", str(tmp_path / "nothing"), "--searchers", "2"),
                             capture_output=True, text=True, timeout=120)
    assert missing.returncode == 2
    assert missing.stderr.strip().splitlines() == [
        f"mts security: {tmp_path / 'nothing'}: no security.json (make the folder with mts security init)"]


def test_bad_secure_arguments_are_one_line_errors(credentials, tmp_path):
    run = subprocess.run(mts("run", "--out", str(tmp_path / "r"), "--searchers", "4", "--secure", str(credentials)),
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        f"mts run: --secure {credentials}: no credentials for searcher-3 (searcher-3.pem is missing; "
        "mts security init makes them for searchers [0, 1, 2])"]
    searcher = subprocess.run(role("searcher", "--secure", str(credentials)), capture_output=True, text=True,
                              timeout=120)
    assert searcher.returncode == 2
    assert searcher.stderr.strip().splitlines()[-1].endswith("--secure needs the searcher's --id: its certificate "
                                                             "is that id's")
    with pytest.raises(ConfigError, match="not a folder"):
        security.zenoh_options(tmp_path / "nowhere", role="target")
    with pytest.raises(ConfigError, match="secure mode: tcp/HOST:PORT or tls/HOST:PORT"):
        security.secure_endpoint("udp/127.0.0.1:7447")


def test_the_compose_file_has_a_service_per_searcher_and_refuses_a_folder_that_lacks_one(credentials, tmp_path):
    compose_file = tmp_path / "secure.yaml"
    done = subprocess.run(mts("security", "compose", str(credentials), "--file", str(compose_file)),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    text = compose_file.read_text()
    services = [line.strip()[:-1] for line in text.splitlines() if line.startswith("  ") and not line.startswith("   ")
                and line.endswith(":")]
    assert services == ["server", "target", "searcher-0", "searcher-1", "searcher-2", "mts-cache"]
    assert "--set searchers.count=3" in text and text.count("--id ") == 3 and "ca.key" not in text.replace(
        str(credentials), "")
    broken = tmp_path / "broken"
    broken.mkdir()
    for path in credentials.iterdir():
        if path.name != "searcher-1.key":
            (broken / path.name).write_bytes(path.read_bytes())
    refused = subprocess.run(mts("security", "compose", str(broken), "--file", str(tmp_path / "b.yaml")),
                             capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1
    assert "no credentials for searcher-1 (searcher-1.key is missing" in refused.stderr
    assert not (tmp_path / "b.yaml").exists()


def test_secure_run_matches_sim(credentials, tmp_path):
    out = tmp_path / "run"
    run = subprocess.run(mts("run", "--quiet", "--no-record", "--out", str(out), "--seed", "3",
                             "--secure", str(credentials), *set_args(*ASSIGNMENTS)),
                         capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert run.returncode == 0, run.stderr
    assert step_lines(out / "trace.jsonl") == _sim_lines(tmp_path / "sim", 3)
    assert json.loads((out / "summary.json").read_text())["messages"]["rejected"] == 0


@pytest.mark.parametrize("victim", ["server", "target"])
def test_a_secure_run_survives_a_restart_unchanged(victim, credentials, tmp_path):
    """In secure mode every message goes through the server's router, so what is sent while a restarted
    server is down is lost: the re-sent broadcast brings the reports and final coverage again."""
    faults = tmp_path / "faults.toml"
    faults.write_text(f'[[process]]\nrole = "{victim}"\nkill_at_step = 5\nrestart_after_s = 0.2\n')
    out = tmp_path / "run"
    run = subprocess.run(mts("run", "--quiet", "--no-record", "--out", str(out), "--seed", "3", "--faults",
                             str(faults), "--secure", str(credentials), *set_args(*ASSIGNMENTS)),
                         capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert run.returncode == 0, run.stderr
    assert step_lines(out / "trace.jsonl") == _sim_lines(tmp_path / "sim", 3)
    summary = json.loads((out / "summary.json").read_text())
    assert [p["exit_code"] for p in summary["processes"] if p["role"] == victim] == [-9, 0]
    assert summary["messages"]["rejected"] == 0


def _spoofed_run(procs, tmp_path: Path, *, secure: Path | None, seed: int) -> tuple[list[str], str]:
    """Server, the spoofer (posing as searcher 0), then the target and searchers: the trace's step
    lines and the spoofer's last line."""
    port, rid, out = free_port(), "spoofed", tmp_path / "run"
    endpoint = f"{'tls' if secure else 'tcp'}/127.0.0.1:{port}"
    extra = ["--secure", str(secure)] if secure else []
    server = procs.start(role("server", "--out", str(out), "--listen", f"tcp/127.0.0.1:{port}", "--run-id", rid,
                              "--seed", str(seed), *extra, *set_args(*ASSIGNMENTS)), name="server")
    spoof_out = tmp_path / "spoofer.out"
    with open(spoof_out, "wb") as handle:
        spoofer = procs.start([sys.executable, str(SPOOFER), endpoint, rid, "6", "6", "3",
                               *([str(secure), "searcher-1"] if secure else [])], name="spoofer", stdout=handle)
    wait_for(lambda: "ready" in spoof_out.read_text(), what="the spoofer", procs=[server, spoofer])
    members = [procs.start(role("target", "--connect", endpoint, "--run-id", rid, *extra), name="target")]
    members += [procs.start(role("searcher", "--connect", endpoint, "--run-id", rid, "--id", str(k), *extra),
                            name=f"searcher{k}") for k in range(3)]
    for p in [server, *members]:
        assert p.wait(timeout=RUN_TIMEOUT_S) == 0, procs.log("server") + procs.log("searcher0")
    assert spoofer.wait(timeout=60) == 0, procs.log("spoofer")
    return step_lines(out / "trace.jsonl"), spoof_out.read_text().strip().splitlines()[-1]


def test_an_impostor_changes_an_open_run(procs, tmp_path):
    lines, spoofed = _spoofed_run(procs, tmp_path, secure=None, seed=4)
    assert spoofed.startswith("spoofed ") and int(spoofed.split()[1]) >= 1
    assert int(spoofed.split()[4]) >= 1  # an open run lets anyone read searcher 0's window
    assert lines != _sim_lines(tmp_path / "sim", 4)


def test_secure_mode_refuses_strangers_and_impostors(procs, tmp_path, credentials):
    stranger_ca = tmp_path / "stranger"
    security.init(stranger_ca, searcher_ids=[0], hosts=[])
    port = free_port()
    server = procs.start(role("server", "--out", str(tmp_path / "probe"), "--listen", f"tcp/127.0.0.1:{port}",
                              "--run-id", "probe", "--secure", str(credentials), *set_args(*ASSIGNMENTS)),
                         name="probe-server")
    endpoint = f"tls/127.0.0.1:{port}"
    legit = security.zenoh_options(credentials, role="searcher", node_id=2)
    with open_session(mode="client", connect=[endpoint], retry_s=60.0, options=legit):  # the server is up
        pass
    no_certificate = {"transport/link/tls/root_ca_certificate": str(credentials / "ca.pem")}
    other_ca = security.zenoh_options(stranger_ca, role="searcher", node_id=0)
    for options in (no_certificate, other_ca):
        with pytest.raises(RunError, match="cannot open a zenoh session"):
            open_session(mode="client", connect=[endpoint], options=options)
    with pytest.raises(RunError, match="cannot open a zenoh session"):  # plain TCP on a TLS port
        open_session(mode="client", connect=[f"tcp/127.0.0.1:{port}"])
    server.terminate()
    server.wait(timeout=60)

    lines, spoofed = _spoofed_run(procs, tmp_path, secure=credentials, seed=4)
    assert spoofed.startswith("spoofed ") and int(spoofed.split()[1]) >= 1  # it tried, at every step
    assert lines == _sim_lines(tmp_path / "sim", 4)  # and the router dropped all of it
    assert int(spoofed.split()[4]) == 0  # searcher 1's certificate reads only searcher 1's window


def test_zenoh_rejects_nothing_of_the_generated_access_control():
    """The rules are valid zenoh config (a router opens with them) for a big team, and zenoh does check
    them: one unknown message kind is refused."""
    rules = security.access_control(list(range(64)))
    with open_session(mode="router", listen=[f"tcp/127.0.0.1:{free_port()}"],
                      options={"access_control": rules}) as session:
        assert isinstance(session, zenoh.Session)
    rules["rules"][0]["messages"] = ["put", "no_such_message"]
    with pytest.raises(RunError, match="unknown variant `no_such_message`"):
        open_session(mode="router", listen=[f"tcp/127.0.0.1:{free_port()}"], options={"access_control": rules})


@pytest.fixture(scope="module")
def insider(tmp_path_factory, credentials) -> dict:
    """One secure run (beliefs 20 ms late, as in issue 28) beside the insider holding searcher 1's certificate
    (tests/integration/insider.py), shared by the tests of every row of docs/secure-mode.md's table of keys
    and rights: the trace's step lines and mts sim's, the insider's counts, each role's counters
    (``--stats``) by name."""
    tmp_path = tmp_path_factory.mktemp("insider")
    logs = tmp_path / "proc-logs"
    logs.mkdir()
    procs = Procs(logs)
    try:
        port, rid, out, seed = free_port(), "insider", tmp_path / "run", 4
        endpoint = f"tls/127.0.0.1:{port}"
        faults = tmp_path / "late.toml"
        faults.write_text("[messages.belief]\ndelay_ms = 20\n")
        common = ["--run-id", rid, "--secure", str(credentials), "--faults", str(faults)]
        stats = {name: tmp_path / f"{name}.stats.json" for name in ("server", "target", "searcher0", "searcher1",
                                                                      "searcher2")}
        server = procs.start(role("server", "--out", str(out), "--listen", f"tcp/127.0.0.1:{port}", "--seed",
                                  str(seed), "--stats", str(stats["server"]), *common, *set_args(*ASSIGNMENTS)),
                             name="server")
        insider_out = tmp_path / "insider.out"
        with open(insider_out, "wb") as handle:
            spy = procs.start([sys.executable, str(INSIDER), endpoint, rid, "6", "6", "3", str(credentials),
                               "searcher-1"], name="insider", stdout=handle)
        wait_for(lambda: "ready" in insider_out.read_text(), what="the insider", procs=[server, spy])
        members = [procs.start(role("target", "--connect", endpoint, "--stats", str(stats["target"]), *common),
                               name="target")]
        members += [procs.start(role("searcher", "--connect", endpoint, "--id", str(k), "--stats",
                                     str(stats[f"searcher{k}"]), *common), name=f"searcher{k}") for k in range(3)]
        for p in [server, *members]:
            assert p.wait(timeout=RUN_TIMEOUT_S) == 0, procs.log("server") + procs.log("target")
        assert spy.wait(timeout=60) == 0, procs.log("insider")
    finally:
        procs.cleanup()
    counts = json.loads(insider_out.read_text().strip().splitlines()[-1])
    lines = step_lines(out / "trace.jsonl")
    return {"lines": lines, "sim": _sim_lines(tmp_path / "sim", seed), "steps": len(lines), "insider": counts,
            "counters": {name: json.loads(path.read_text())["messages"] for name, path in stats.items()}}


def test_an_insider_with_another_certificate_changes_nothing(insider):
    """Issue 28's attack, and every other forgery on every key, for the whole run: the trace is mts sim's
    byte for byte (searcher 0 sensed at every step: before, it sensed nothing in 249 of 250 steps), the
    insider tried at every step, and the real holder of its certificate had nothing refused."""
    assert insider["lines"] == insider["sim"]
    assert insider["insider"]["steps"] >= insider["steps"] - 2, insider["insider"]
    assert insider["counters"]["searcher1"]["rejected"] == 0


# The rows of docs/secure-mode.md's table of keys and rights, as the insider (searcher 1's certificate) tries
# them as another identity: its queries that the router must drop (no answer, no refusal: they never reach
# a queryable) and those on its own key naming another identity that the receiver must refuse (an error
# reply, and the receiver's ``rejected``); its puts on other identities' keys, subscriptions, queryables and
# tokens show in the trace (the test above) and in what reached it (nothing foreign, below).
ROWS = {
    "server/belief/searcher/<i>": (["ask the victim's belief"], {}),
    "server/belief/target": (["ask the target's belief"], {}),
    "searcher/<i>/coverage/<j>": (["ask another mailbox"], {"searcher0": None, "searcher2": None}),
    "searcher/<i>/report": (["ask the victim's report"], {"server": None}),
    "target/sense/<i>": (["sense on the victim's key", "sense on a wildcard"],
                         {"target": "sense naming the victim on its own key"}),
    "control/join/*": (["join as the victim", "join as the target", "join asking for an id"],
                       {"server": "join naming the victim on its own key"}),
}


@pytest.mark.parametrize("row", sorted(ROWS))
def test_an_insider_is_refused_by_the_router_or_the_receiver(row, insider):
    steps, counts, counters = insider["steps"], insider["insider"], insider["counters"]
    dropped, refused = ROWS[row]
    for label in dropped:
        assert counts["answers"].get(label, 0) == 0 and counts["refusals"].get(label, 0) == 0, (label, counts)
    for receiver, label in refused.items():
        assert counters[receiver]["rejected"] >= steps - 2, (receiver, counters[receiver])  # counted, each step
        if label is not None:
            assert counts["answers"].get(label, 0) == 0 and counts["refusals"][label] >= steps - 2, counts
    # the server refused one forged report and one forged join a step, and nothing else: a forged truth,
    # belief, stop or report of searcher 0 that reached it would be taken (a trace that differs) or refused
    # (more than that)
    assert counters["server"]["rejected"] <= counts["steps"] + counts["refusals"].get(
        "join naming the victim on its own key", 0)


def test_an_insider_asking_the_most_copies_gets_only_its_own_traffic(insider):
    """The amplification case: asking MAX_COPIES copies of everything on every step, nothing of another
    identity reaches the insider, and of its own at most MAX_COPIES copies of its own traffic (one belief
    a step) and of each answer it asked for (its belief and its two mailboxes, each step)."""
    counts = insider["insider"]
    assert counts["received"].get("foreign", 0) == 0, counts["foreign_keys"]
    assert counts["answers"].get("ask its own belief", 0) > 0  # its asks were answered: the bound below is live
    asked_own = counts["steps"] * 3
    assert counts["received"].get("own", 0) <= MAX_COPIES * (counts["steps"] + asked_own) + 1, counts  # + the stop
