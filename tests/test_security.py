"""Certificates, access control and mTLS (manet_mesh.security): the rules' shape, and real
Zenoh sessions on 127.0.0.1 through a router carrying them.

Why live sessions: Zenoh's ACL semantics are easy to get wrong silently (a denied put or
subscriber gives no error, it just receives nothing), so each property is shown end to end.
No sleeps: a test waits for a publisher to match a subscriber, then for a marker message
put after the forged ones on the same link (one subscriber keeps its samples in order).
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import queue
import socket
import stat
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from manet_mesh.scenario import load_scenario
from manet_mesh.security import certs as certs_mod
from manet_mesh.security.acl import acl_config, apply
from manet_mesh.security.certs import CertSet, make_certs
from manet_mesh.swarm.bus import Keys, cell_subscription, subscriptions
from tests.deadlines import scaled, wait_for

RUN = "sec"
NODES = ["base", "antenna-3", "antenna-4", "agent"]
WAIT = 10.0  # budget of one wait on an idle machine [s]
K = Keys(RUN)


def rules_of(acl: dict[str, Any], subject: str, flow: str, message: str) -> list[str]:
    """Key expressions allowed to CN `subject` for `message` in `flow`."""
    sid = {s["id"] for s in acl["subjects"] if subject in s["cert_common_names"]}
    rids = {r for p in acl["policies"] if sid & set(p["subjects"]) for r in p["rules"]}
    return [k for r in acl["rules"] if r["id"] in rids and flow in r["flows"]
            and message in r["messages"] for k in r["key_exprs"]]


def covered(expr: str, allowed: list[str]) -> bool:
    return any(zenoh.KeyExpr(a).includes(zenoh.KeyExpr(expr)) for a in allowed)


def test_every_policy_names_existing_rules_and_subjects() -> None:
    acl = acl_config(RUN, NODES)
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rule_ids = [r["id"] for r in acl["rules"]]
    subject_ids = [s["id"] for s in acl["subjects"]]
    assert len(set(rule_ids)) == len(rule_ids) and len(set(subject_ids)) == len(subject_ids)
    for p in acl["policies"]:
        assert set(p["rules"]) <= set(rule_ids) and set(p["subjects"]) <= set(subject_ids)
    cns = {cn for s in acl["subjects"] for cn in s["cert_common_names"]}
    assert cns == {*NODES, "launcher", "router"}
    json.dumps(acl)  # what goes into insert_json5


def test_a_node_puts_only_on_its_own_keys() -> None:
    acl = acl_config(RUN, NODES)
    mine = rules_of(acl, "antenna-3", "ingress", "put")
    for other in ("base", "antenna-4", "launcher"):
        for a in mine:
            for b in rules_of(acl, other, "ingress", "put"):
                assert not zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b)), (a, b)
    for forged in (K.msg("base"), K.elect("antenna-4"), K.start(), K.grant(),
                   K.cell((1, 2), "pose", "base"), K.to("antenna-3", "antenna-4")):
        assert not covered(forged, mine), forged
    assert covered(K.alive("antenna-3", "abc"),
                   rules_of(acl, "antenna-3", "ingress", "liveliness_token"))
    assert not covered(K.alive("base", "abc"),
                       rules_of(acl, "antenna-3", "ingress", "liveliness_token"))


@pytest.mark.parametrize("scoped", [False, True])
@pytest.mark.parametrize("every_pose", [False, True])
def test_every_declared_subscriber_is_allowed(scoped: bool, every_pose: bool) -> None:
    acl = acl_config(RUN, NODES)
    exprs = [*subscriptions(K, "antenna-3", scoped=scoped, every_pose=every_pose),
             cell_subscription(K, (-3, 7), every_pose=every_pose), K.start(), K.grant()]
    allowed = rules_of(acl, "antenna-3", "ingress", "declare_subscriber")
    assert all(covered(e, allowed) for e in exprs), exprs
    assert not covered(f"{K.prefix}/to/base/elect/*", allowed)  # base's unicast only
    assert not covered(f"{K.prefix}/**", allowed)  # wider than the rules: refused
    observer = [*subscriptions(K, "launcher", scoped=scoped, every_pose=every_pose,
                               observer=True), f"{K.prefix}/vt/done/*"]
    assert all(covered(e, rules_of(acl, "launcher", "ingress", "declare_subscriber"))
               for e in observer)


def test_bad_names_are_refused_by_name(tmp_path: Path) -> None:
    for bad in ("a/b", "*", "ca", "", "x" * 65, "../up", "a b"):
        with pytest.raises(ValueError, match="certificate name"):
            make_certs(tmp_path, ["base", bad])
    with pytest.raises(ValueError, match="'ant\\$1'"):
        acl_config(RUN, ["ant$1"])


def test_certificates_carry_name_hosts_and_usage(tmp_path: Path) -> None:
    cs = make_certs(tmp_path, ["base", "router"], hosts=["localhost", "127.0.0.1", "::1"])
    ca = x509.load_pem_x509_certificate(cs.ca.read_bytes())
    for name in ("base", "router"):
        cert = x509.load_pem_x509_certificate(cs.cert(name).read_bytes())
        cert.verify_directly_issued_by(ca)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert san.get_values_for_type(x509.DNSName) == ["localhost"]
        assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("127.0.0.1"),
                                                           ipaddress.ip_address("::1")]
        eku = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert set(eku) == {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH}
        assert stat.S_IMODE(cs.key(name).stat().st_mode) == 0o600
    assert stat.S_IMODE((tmp_path / "ca.key").stat().st_mode) == 0o600
    with pytest.raises(FileExistsError, match=r"ca\.pem"):
        make_certs(tmp_path, ["base"])
    make_certs(tmp_path, ["base"], force=True)


def test_load_names_the_missing_file(tmp_path: Path) -> None:
    make_certs(tmp_path, ["base", "antenna-3"])
    assert set(CertSet.load(tmp_path).pairs) == {"base", "antenna-3"}
    (tmp_path / "antenna-3.key").unlink()
    with pytest.raises(FileNotFoundError, match=r"antenna-3\.key"):
        CertSet.load(tmp_path, ["base", "antenna-3"])


def test_cli_writes_one_cert_per_node_router_and_launcher(tmp_path: Path,
                                                         capsys: Any) -> None:
    parser = argparse.ArgumentParser()
    certs_mod.add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["certs", str(tmp_path), "--scenario", "zigzag"])
    assert args.func(args) == 0
    names = {n.name for n in load_scenario("zigzag").nodes} | {"router", "launcher"}
    assert set(CertSet.load(tmp_path).pairs) == names
    assert "router" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="exists already"):
        args.func(args)


# --- live: a router session with mTLS and the ACL, client sessions on 127.0.0.1 --------

def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def config(mode: str, listen: list[str], connect: list[str]) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    return conf


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> CertSet:
    return make_certs(tmp_path_factory.mktemp("certs"), [*NODES, "router", "launcher"])


@pytest.fixture(scope="module")
def hub(certs: CertSet) -> Iterator[str]:
    endpoint = f"tls/localhost:{free_port()}"
    conf = apply(config("router", [endpoint], []), certs, "router", listen=True,
                 acl=acl_config(RUN, NODES))
    with zenoh.open(conf):
        yield endpoint


def client(certs: CertSet, name: str, hub: str) -> Any:
    return zenoh.open(apply(config("client", [], [hub]), certs, name, listen=False))


def expect(q: queue.Queue[str], *keys: str) -> list[str]:
    """Every key received until each of `keys` was; AssertionError after the budget."""
    seen: list[str] = []
    deadline = time.monotonic() + scaled(WAIT)
    while not set(keys) <= set(seen):
        try:
            seen.append(q.get(timeout=max(0.0, deadline - time.monotonic())))
        except queue.Empty:
            raise AssertionError(f"{keys} never all arrived; got {seen}") from None
    return seen


def test_own_key_delivered_forged_keys_dropped(certs: CertSet, hub: str) -> None:
    got: queue.Queue[str] = queue.Queue()
    live: queue.Queue[str] = queue.Queue()
    with client(certs, "launcher", hub) as obs, client(certs, "antenna-3", hub) as a3:
        sub = obs.declare_subscriber(f"{K.prefix}/**", lambda s: got.put(str(s.key_expr)))
        lsub = obs.liveliness().declare_subscriber(f"{K.prefix}/alive/**",
                                                   lambda s: live.put(str(s.key_expr)))
        own, forged = K.cell((0, 0), "pose", "antenna-3"), [K.msg("base"), K.elect("antenna-4")]
        pubs = [a3.declare_publisher(k) for k in [*forged, own]]
        # the router told antenna-3 of the subscriber: the forged puts do leave the client
        wait_for(lambda: all(p.matching_status.matching for p in pubs), WAIT, "matching")
        for p in pubs:
            p.put(b"x")
        assert expect(got, own) == [own]  # the forged ones, put first, were dropped
        fake = a3.liveliness().declare_token(K.alive("base", "f0"))
        token = a3.liveliness().declare_token(K.alive("antenna-3", "i0"))
        assert expect(live, K.alive("antenna-3", "i0")) == [K.alive("antenna-3", "i0")]
        for item in (*pubs, fake, token, lsub, sub):
            item.undeclare()


def test_node_subscriptions_receive_through_the_acl(certs: CertSet, hub: str) -> None:
    base_q: queue.Queue[str] = queue.Queue()
    a4_q: queue.Queue[str] = queue.Queue()
    with (client(certs, "base", hub) as base, client(certs, "antenna-4", hub) as a4,
          client(certs, "antenna-3", hub) as a3):
        keep = [base.declare_subscriber(e, lambda s: base_q.put(str(s.key_expr))) for e in
                [*subscriptions(K, "base", scoped=True, every_pose=True),
                 cell_subscription(K, (0, 0), every_pose=True), K.start(), K.grant()]]
        keep += [a4.declare_subscriber(e, lambda s: a4_q.put(str(s.key_expr))) for e in
                 [*subscriptions(K, "antenna-4", scoped=True, every_pose=False),
                  cell_subscription(K, (0, 0), every_pose=False)]]
        keep += [s.liveliness().declare_subscriber(f"{K.prefix}/alive/**",
                                                   lambda smp, q=q: q.put(str(smp.key_expr)),
                                                   history=True)
                 for s, q in ((base, base_q), (a4, a4_q))]
        keep.append(a3.liveliness().declare_token(K.alive("antenna-3", "i1")))
        for q in (base_q, a4_q):
            expect(q, K.alive("antenna-3", "i1"))
        pose, to = K.cell((0, 0), "pose", "antenna-3"), K.to("antenna-4", "antenna-3")
        pubs = [a3.declare_publisher(k) for k in (pose, to)]
        wait_for(lambda: all(p.matching_status.matching for p in pubs), WAIT, "matching")
        for p in pubs:
            p.put(b"x")
        expect(base_q, pose)  # through cell/*/*/pose/* and cell/0/0/pose/*
        expect(a4_q, pose, to)  # through cell/0/0/*/* and to/antenna-4/elect/*
        replies: queue.Queue[str] = queue.Queue()
        base.liveliness().get(f"{K.prefix}/alive/**",
                              lambda r: replies.put(str(r.ok.key_expr)) if r.ok else None)
        expect(replies, K.alive("antenna-3", "i1"))
        for item in (*pubs, *reversed(keep)):
            item.undeclare()


@pytest.mark.parametrize("how", ["no certificate", "another CA"])
def test_a_client_without_our_certificate_cannot_connect(certs: CertSet, hub: str,
                                                         tmp_path: Path, how: str) -> None:
    conf = config("client", [], [hub])
    if how == "no certificate":
        conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(certs.ca)))
        conf.insert_json5("transport/link/tls/enable_mtls", "true")
    else:  # trusts our CA but shows a certificate of its own CA, with a node's name
        rogue = make_certs(tmp_path, ["antenna-3"])
        apply(conf, rogue, "antenna-3", listen=False)
        conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(certs.ca)))
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(conf)  # a client gives up at once (connect/timeout_ms 0 in client mode)
