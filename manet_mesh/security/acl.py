"""Zenoh access control and TLS settings for one run: each name puts on its own keys only.

Why: a router forwards whatever a session puts; without rules a process holding any
certificate of the swarm could publish `msg/base` and be taken for the base.  Here the
router (the enforcement point of the star topology; in a peer mesh every peer must carry it)
knows each session by its certificate's common name and allows, per name:

- ingress put: that node's own keys (bus.py), so no wildcard rule lets antenna-3 put on
  `msg/base` or `elect/antenna-4`; the launcher puts `start` and `vt/grant` only;
- ingress declare_subscriber / declare_liveliness_subscriber / liveliness_query: exactly
  the expressions the transport declares (transport.py, bus.subscriptions,
  bus.cell_subscription).  A rule allows a declaration only if one of its key expressions
  *includes* the declared one: a subscriber wider than the rules is refused and hears nothing;
- ingress liveliness_token: `alive/<name>/*`;
- egress: with `default_permission "deny"` Zenoh filters both flows, so what the router
  sends to a session (samples, tokens, the subscriber declarations a publisher is told of)
  must be allowed too: the keys that session subscribes to.

Key space: bus.py.  The router's own session is not a transport and is never filtered; the
`router` subject matters only between routers (`manet-mesh router --connect`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from manet_mesh.security.certs import CertSet, check_name
from manet_mesh.swarm.bus import run_prefix

Rule = dict[str, Any]


def node_puts(p: str, name: str) -> list[str]:
    """Every key node `name` publishes on (bus.Keys), its liveliness token aside."""
    return [f"{p}/msg/{name}", f"{p}/elect/{name}", f"{p}/cell/*/*/pose/{name}",
            f"{p}/cell/*/*/elect/{name}", f"{p}/to/*/elect/{name}", f"{p}/all/pose/{name}",
            f"{p}/vt/done/{name}"]


def node_subscriptions(p: str, name: str) -> list[str]:
    """The union of what a node's transport may declare (bus.subscriptions in any mode,
    cell_subscription of any cell, the grant and start subscribers)."""
    return [f"{p}/msg/*", f"{p}/elect/*", f"{p}/all/*/*", f"{p}/cell/*/*/pose/*",
            f"{p}/cell/*/*/*/*", f"{p}/cell/*/*/elect/*", f"{p}/to/{name}/elect/*",
            f"{p}/start", f"{p}/vt/grant"]


def _rule(rule_id: str, flow: str, messages: Sequence[str], keys: Sequence[str]) -> Rule:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": list(messages),
            "key_exprs": list(keys)}


def _listener(rule_id: str, subs: Sequence[str], alive: str) -> list[Rule]:
    """What a subscriber needs: declare (ingress), then receive (egress)."""
    return [
        _rule(f"{rule_id}-sub", "ingress", ["declare_subscriber"], subs),
        _rule(f"{rule_id}-live", "ingress",
              ["declare_liveliness_subscriber", "liveliness_query"], [alive]),
        _rule(f"{rule_id}-recv", "egress", ["put", "delete"], subs),
        _rule(f"{rule_id}-recv-live", "egress", ["liveliness_token"], [alive]),
    ]


def acl_config(run_id: str, node_names: Sequence[str], *, observer: str = "launcher",
               router: str = "router") -> dict[str, Any]:
    """The JSON object for the Zenoh config key `access_control` of run `run_id`."""
    p = run_prefix(run_id)
    names = [check_name(n) for n in node_names]
    if len({*names, observer, router}) != len(names) + 2:
        raise ValueError(f"names {names}, observer {observer!r}, router {router!r}: "
                         "expected distinct names")
    alive_all = f"{p}/alive/**"
    rules: list[Rule] = [
        # A client only sends a put once the router told it of a matching subscriber
        # (measured: denied, nothing arrives, not even `session.put`).  Who subscribes
        # where is no secret: every subject may be told.
        _rule("see-subscribers", "egress", ["declare_subscriber"], [f"{p}/**"]),
    ]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def grant(subject: str, own: list[Rule]) -> None:
        subjects.append({"id": f"s-{subject}", "cert_common_names": [subject]})
        rules.extend(own)
        policies.append({"id": f"p-{subject}", "subjects": [f"s-{subject}"],
                         "rules": ["see-subscribers", *(r["id"] for r in own)]})

    for n in names:
        grant(n, [_rule(f"{n}-put", "ingress", ["put", "delete"], node_puts(p, n)),
                  _rule(f"{n}-token", "ingress", ["liveliness_token"], [f"{p}/alive/{n}/*"]),
                  *_listener(n, node_subscriptions(p, n), alive_all)])
    grant(check_name(observer),
          [_rule(f"{observer}-put", "ingress", ["put"], [f"{p}/start", f"{p}/vt/grant"]),
           *_listener(observer, [f"{p}/**"], alive_all)])
    everything = ["put", "delete", "declare_subscriber", "liveliness_token",
                  "declare_liveliness_subscriber", "liveliness_query"]
    grant(check_name(router), [_rule(f"{router}-in", "ingress", everything, [f"{p}/**"]),
                               _rule(f"{router}-out", "egress", everything, [f"{p}/**"])])
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def tls_config(certs: CertSet, name: str, *, listen: bool,
               connect: bool | None = None) -> dict[str, object]:
    """`transport/link/tls/...` settings (keys relative to `transport/link/tls`) for process
    `name`: trust the swarm's CA, present `name`'s certificate on the listening side
    (`listen`) and/or the connecting side (`connect`, by default `not listen`: a router
    joining another router, or a listening peer, does both), and require the other end's
    certificate (mTLS: both ends must set it, else the handshake fails)."""
    sides = [s for s, on in (("listen", listen),
                             ("connect", not listen if connect is None else connect)) if on]
    conf: dict[str, object] = {"root_ca_certificate": str(certs.ca), "enable_mtls": True}
    for side in sides:
        conf[f"{side}_certificate"] = str(certs.cert(name))
        conf[f"{side}_private_key"] = str(certs.key(name))
    return conf


def apply(conf: Any, certs: CertSet, name: str, *, listen: bool,
          connect: bool | None = None, acl: dict[str, Any] | None = None) -> Any:
    """`conf` (a zenoh.Config) with `name`'s TLS settings and, given, the access control;
    the same `insert_json5` style as transport.zenoh_config."""
    for key, value in tls_config(certs, name, listen=listen, connect=connect).items():
        conf.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    if acl is not None:
        conf.insert_json5("access_control", json.dumps(acl))
    return conf
