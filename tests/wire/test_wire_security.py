"""minesar.wire.security without sessions: the access-control document the learner hands Zenoh,
exactly, and every refusal of the --auth and --tls files with its message. The end-to-end
behaviour of the same rules (forgeries refused by a real learner session, an ACL-off control):
tests/wire/test_authorization.py."""
from __future__ import annotations

import pytest

from minesar.wire.security import (TLS_KEYS, access_control, actor_ids_allowed, credentials_user,
                                   read_dictionary_users, read_tls_file, zenoh_config)

LEARNER_EGRESS = ["put", "delete", "reply", "declare_subscriber", "declare_queryable", "query",
                  "declare_liveliness_subscriber", "liveliness_query", "liveliness_token"]


def test_access_control_document_exactly():
    assert access_control(["alice", "bob"]) == {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {"id": "actor-reads-weights", "permission": "allow", "flows": ["ingress"],
             "messages": ["declare_subscriber", "query"], "key_exprs": ["minesar/*/weights"]},
            {"id": "learner-to-actors", "permission": "allow", "flows": ["egress"],
             "messages": LEARNER_EGRESS, "key_exprs": ["minesar/**"]},
            {"id": "own-keys-alice", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
             "key_exprs": ["minesar/*/traj/*/alice-$*", "minesar/*/stats/alice-$*"]},
            {"id": "own-token-alice", "permission": "allow", "flows": ["ingress"],
             "messages": ["liveliness_token"], "key_exprs": ["minesar/*/alive/alice-$*"]},
            {"id": "own-keys-bob", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
             "key_exprs": ["minesar/*/traj/*/bob-$*", "minesar/*/stats/bob-$*"]},
            {"id": "own-token-bob", "permission": "allow", "flows": ["ingress"],
             "messages": ["liveliness_token"], "key_exprs": ["minesar/*/alive/bob-$*"]},
        ],
        "subjects": [{"id": "actors", "usernames": ["alice", "bob"]},
                     {"id": "user-alice", "usernames": ["alice"]},
                     {"id": "user-bob", "usernames": ["bob"]}],
        "policies": [{"id": "actors", "rules": ["actor-reads-weights", "learner-to-actors"], "subjects": ["actors"]},
                     {"id": "user-alice", "rules": ["own-keys-alice", "own-token-alice"], "subjects": ["user-alice"]},
                     {"id": "user-bob", "rules": ["own-keys-bob", "own-token-bob"], "subjects": ["user-bob"]}],
    }
    a, b = access_control(["u"]), access_control(["u"])
    a["rules"][1]["messages"].append("x")
    assert "x" not in b["rules"][1]["messages"]                    # each document has its own lists


def test_read_tls_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"^--tls: no file .*absent\.yaml$"):
        read_tls_file(str(tmp_path / "absent.yaml"))
    f = tmp_path / "tls.yaml"
    f.write_text("")
    assert read_tls_file(str(f)) == {"tls_root_ca": None, "tls_cert": None, "tls_key": None, "mtls": False}
    f.write_text("root_ca: ca.pem\ncert: c.pem\nkey: c.key\nmtls: true\n")
    assert read_tls_file(str(f)) == {"tls_root_ca": "ca.pem", "tls_cert": "c.pem", "tls_key": "c.key", "mtls": True}
    f.write_text("root_ca: ca.pem\n")
    assert read_tls_file(str(f))["mtls"] is False
    f.write_text("root_ca: [\n")
    with pytest.raises(ValueError, match=r"^--tls .*tls\.yaml: not valid YAML \("):
        read_tls_file(str(f))
    f.write_text("root_ca: a\ncertificate: b\nzz: 1\n")
    with pytest.raises(ValueError, match=r"unknown keys \['certificate', 'zz'\]; allowed \['root_ca', 'cert', 'key', 'mtls'\]$"):
        read_tls_file(str(f))
    f.write_text("- a\n- b\n")
    with pytest.raises(ValueError, match=r"unknown keys \['a', 'b'\]"):
        read_tls_file(str(f))
    f.write_text("42\n")                                            # not a mapping at all
    with pytest.raises(ValueError, match=r"unknown keys 42; allowed"):
        read_tls_file(str(f))
    assert TLS_KEYS == ("root_ca", "cert", "key", "mtls")


def test_read_dictionary_users_refusals_name_file_and_line(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"^--auth: no file .*absent$"):
        read_dictionary_users(str(tmp_path / "absent"))
    f = tmp_path / "u.txt"
    f.write_text("  # actors\n\n  alice:pw  \nbob:p:w\n")
    assert read_dictionary_users(str(f)) == ["alice", "bob"]
    for text, line, what in [("alice:pw\nbob\n", 2, "want 'user:password'"),
                             ("alice:\n", 1, "want 'user:password'"),
                             (":pw\n", 1, "want 'user:password'"),
                             ("alice:pw\n\n-x:pw\n", 3, "user name '-x' must be 1..64 of"),
                             ("alice:pw\nalice:pw2\n", 2, "user 'alice' listed twice")]:
        f.write_text(text)
        with pytest.raises(ValueError, match=rf"^--auth {f}:{line}: {what}"):
            read_dictionary_users(str(f))
    f.write_text("# nobody\n\n")
    with pytest.raises(ValueError, match=rf"^--auth {f}: no 'user:password' line$"):
        read_dictionary_users(str(f))
    f.write_text("-" + "b" * 100 + ":pw\n")
    with pytest.raises(ValueError) as e:
        read_dictionary_users(str(f))
    assert str(e.value) == (f"--auth {f}:1: user name {('-' + 'b' * 69)!r} must be 1..64 of [A-Za-z0-9_.-] "
                            "starting with a letter or digit (actor ids are USER-0, USER-1, ...)")
    f.write_text("a" * 65 + ":pw\n")
    with pytest.raises(ValueError, match=r":1: user name 'a{65}'"):
        read_dictionary_users(str(f))
    f.write_text("a" * 64 + ":pw\n")
    assert read_dictionary_users(str(f)) == ["a" * 64]


def test_actor_ids_and_credentials(tmp_path):
    actor_ids_allowed("alice", [])
    actor_ids_allowed("alice", ["alice-0", "alice-x-9"])
    with pytest.raises(ValueError) as e:
        actor_ids_allowed("alice", ["alice-0", "bob-1", "alice1", "x", "y"])
    assert str(e.value) == ("--auth as user 'alice': actor ids must start with 'alice-' (the learner accepts this "
                            "user's data only on those keys), got ['bob-1', 'alice1', 'x']; leave --actor-prefix out "
                            "or make it start with 'alice'")
    cred = tmp_path / "c.txt"
    cred.write_text("# me\nmallory:pw-m\n")
    assert credentials_user(str(cred)) == "mallory"


def test_zenoh_config_for_learner_and_actor(tmp_path):
    users = tmp_path / "users.txt"
    users.write_text("alice:pw-a\n")
    learner = zenoh_config(listen=["tcp/127.0.0.1:7447"], auth_dictionary=str(users))
    assert learner.mode == "peer" and learner.listen == ["tcp/127.0.0.1:7447"] and learner.connect == []
    assert learner.overrides == {"access_control": access_control(["alice"])}
    assert learner.settings()["transport/auth/usrpwd/dictionary_file"] == str(users)
    open_learner = zenoh_config(listen=["tcp/127.0.0.1:7447"], auth_dictionary=str(users), authorize=False)
    assert open_learner.overrides == {} and open_learner.auth_dictionary_file == str(users)
    assert zenoh_config(listen=["tcp/127.0.0.1:7447"]).overrides == {}
    cred = tmp_path / "alice.txt"
    cred.write_text("alice:pw-a\n")
    actor = zenoh_config(connect=["tcp/127.0.0.1:7447"], auth_credentials=str(cred))
    assert actor.listen == [] and actor.connect == ["tcp/127.0.0.1:7447"] and actor.overrides == {}
    s = actor.settings()
    assert s["transport/auth/usrpwd/user"] == "alice" and s["transport/auth/usrpwd/password"] == "pw-a"
    for name in ("ca.pem", "c.pem", "c.key"):
        (tmp_path / name).write_text("x")
    tls = tmp_path / "tls.yaml"
    tls.write_text(f"root_ca: {tmp_path / 'ca.pem'}\ncert: {tmp_path / 'c.pem'}\nkey: {tmp_path / 'c.key'}\nmtls: true\n")
    t = zenoh_config(listen=["tls/localhost:7447"], tls=str(tls))
    assert (t.tls_root_ca, t.tls_cert, t.tls_key, t.mtls) == (str(tmp_path / "ca.pem"), str(tmp_path / "c.pem"),
                                                              str(tmp_path / "c.key"), True)
    assert t.settings()["transport/link/tls/enable_mtls"] is True
    # refused before anything starts, naming what is wrong
    with pytest.raises(FileNotFoundError, match="--auth: no file"):
        zenoh_config(listen=["tcp/127.0.0.1:7447"], auth_dictionary=str(tmp_path / "nope"))
    with pytest.raises(FileNotFoundError, match="auth_dictionary_file: no file"):
        zenoh_config(listen=["tcp/127.0.0.1:7447"], auth_dictionary=str(tmp_path / "nope"), authorize=False)
    tls.write_text(f"cert: {tmp_path / 'c.pem'}\n")
    with pytest.raises(ValueError, match="TLS needs both tls_cert and tls_key"):
        zenoh_config(listen=["tls/localhost:7447"], tls=str(tls))
