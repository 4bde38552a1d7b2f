"""``asv keys`` (signing keys: new, rotate, show) and the shipped deployment config
(configs/deploy/companion.yaml): signing on, zenoh only over TLS to authenticated users with roles, and a
signing key others can read refused before the companion opens anything."""

from __future__ import annotations

import shutil
import stat
import subprocess
import sys

import pytest

from asv.keys import fingerprint, main as keys_main, read_key
from tests.conftest import CONFIGS, ROOT, free_udp_port

DEPLOY = CONFIGS / "deploy" / "companion.yaml"


def mode(p):
    return stat.S_IMODE(p.stat().st_mode)


def test_new_rotate_show(tmp_path, capsys):
    k = tmp_path / "mavlink.key"
    assert keys_main(["new", str(k)]) == 0
    key = read_key(k)
    assert len(key) == 32 and mode(k) == 0o600 and len(k.read_text().strip()) == 64
    out = capsys.readouterr().out
    assert fingerprint(key) in out and key.hex() not in out          # the key itself is never printed
    # an existing key is kept unless --force
    assert keys_main(["new", str(k)]) == 2 and read_key(k) == key
    assert "exists" in capsys.readouterr().err
    assert keys_main(["rotate", str(k)]) == 0
    new = read_key(k)
    prev = tmp_path / "mavlink.key.prev"
    assert new != key and read_key(prev) == key and mode(prev) == 0o600 and mode(k) == 0o600
    out = capsys.readouterr().out
    assert fingerprint(key) in out and fingerprint(new) in out
    assert keys_main(["show", str(k)]) == 0 and "private" in capsys.readouterr().out
    k.chmod(0o644)
    assert keys_main(["show", str(k)]) == 2 and "chmod 600" in capsys.readouterr().out
    assert keys_main(["new", str(k), "--force"]) == 0 and read_key(k) != new and mode(k) == 0o600


@pytest.mark.parametrize("content, why", [(b"", "64 hex"), (b"zz" * 32, "64 hex"), (b"ab" * 31, "64 hex"),
                                          (b"\xff" * 5000, "bytes is not a signing key")])
def test_bad_key_files_are_clear_errors(tmp_path, capsys, content, why):
    k = tmp_path / "bad.key"
    k.write_bytes(content)
    assert keys_main(["show", str(k)]) == 2 and why in capsys.readouterr().err
    assert keys_main(["rotate", str(tmp_path / "missing.key")]) == 2
    assert keys_main(["show", str(tmp_path)]) == 2 and "not a regular file" in capsys.readouterr().err
    assert keys_main(["new", str(tmp_path / "no" / "such" / "k")]) == 2
    assert keys_main([]) == 2


def deploy_folder(tmp_path):
    d = tmp_path / "etc-asv"
    (d / "tls").mkdir(parents=True)
    shutil.copy(DEPLOY, d / "companion.yaml")
    assert keys_main(["new", str(d / "mavlink.key")]) == 0
    (d / "users.txt").write_text("alice:0123456789abcdef\nviewer1:fedcba9876543210\n")
    (d / "users.txt").chmod(0o600)
    (d / "roles.yaml").write_text("users: {alice: operator, viewer1: viewer}\n")
    for name in ("vehicle.crt", "ca.crt", "vehicle.key"):
        (d / "tls" / name).write_text("placeholder\n")
    (d / "tls" / "vehicle.key").chmod(0o600)
    return d


def test_the_deployment_config_signs_and_authenticates(tmp_path):
    from companion.config import load_config
    from companion.security import SecurityError, resolve_access

    d = deploy_folder(tmp_path)
    cfg = load_config(d / "companion.yaml")
    assert cfg.bridge.signing.enabled and cfg.bridge.signing.key_file == "mavlink.key"
    assert all(e.startswith("tls/") for e in cfg.zenoh.listen) and cfg.bridge.autopilot_sysid == 1
    access = resolve_access(cfg.security, listen=cfg.zenoh.listen, connect=cfg.zenoh.connect, base_dir=d)
    assert access.authenticated and access.roles == {"alice": "operator", "viewer1": "viewer"}
    # the same config without the users file: the network endpoint is refused
    from dataclasses import replace
    with pytest.raises(SecurityError, match="authentication"):
        resolve_access(replace(cfg.security, users_file="", roles_file=""), listen=cfg.zenoh.listen,
                       connect=cfg.zenoh.connect, base_dir=d)


def test_a_signing_key_others_can_read_is_refused_before_anything_opens(tmp_path):
    d = deploy_folder(tmp_path)
    (d / "mavlink.key").chmod(0o644)
    r = subprocess.run([sys.executable, "-m", "asv", "companion", "--config", str(d / "companion.yaml"),
                        "--run-dir", str(tmp_path / "runs"), "--no-zenoh", "--autopilot",
                        f"udpin://127.0.0.1:{free_udp_port()}"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr[-2000:]
    assert "readable by others" in r.stderr and "chmod 600" in r.stderr and "Traceback" not in r.stderr
