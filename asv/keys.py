"""``asv keys``: make, rotate and inspect MAVLink 2 signing keys.

For: whoever deploys a vehicle with signed MAVLink (``bridge.signing`` in the companion's config,
``configs/deploy/companion.yaml``; ``asv sim --signing-key FILE``; PX4 takes the same 32 bytes through
SETUP_SIGNING, see docs/faults.md).
Consumes: a key file path.  Produces: key files of 64 hex digits and a newline, created with mode 600 (never
readable by group or others, like ssh's keys), and fingerprints (the first 16 hex digits of the key's
SHA-256) that identify a key in logs and notes without revealing it.

- ``asv keys new FILE [--force]``: a fresh random key (``secrets.token_bytes``); an existing file is kept
  unless ``--force``.
- ``asv keys rotate FILE``: a fresh key in FILE, the previous one kept as ``FILE.prev`` (mode 600) until
  every link has moved to the new one; both fingerprints are printed.
- ``asv keys show FILE``: the fingerprint and whether the file's permissions are private enough for the
  companion to accept it.
Exit codes: 0 done, 2 bad input (unreadable or malformed key, unsafe path, file exists).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import secrets
import stat
import sys
from pathlib import Path

KEY_BYTES = 32


class KeyFileError(Exception):
    pass


def fingerprint(key: bytes) -> str:
    """The first 16 hex digits of the key's SHA-256: names a key without giving it away."""
    return hashlib.sha256(key).hexdigest()[:16]


def read_key(path: Path) -> bytes:
    """A key file: 64 hex digits (whitespace ignored) or exactly 32 raw bytes."""
    try:
        st = path.stat()
    except OSError as exc:
        raise KeyFileError(f"{path}: {exc.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f"{path}: not a regular file")
    if st.st_size > 4096:
        raise KeyFileError(f"{path}: {st.st_size} bytes is not a signing key (64 hex digits)")
    raw = path.read_bytes()
    if len(raw) == KEY_BYTES:
        return raw
    try:
        key = bytes.fromhex(raw.decode("ascii").strip())
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"{path}: a signing key is 64 hex digits or 32 raw bytes")
    return key


def is_private(path: Path) -> bool:
    return not (path.stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO))


def write_key(path: Path, key: bytes, *, replace: bool) -> None:
    """Write ``key`` as hex with mode 600; atomically (a temporary file renamed over the target)."""
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"a signing key is {KEY_BYTES} bytes, got {len(key)}")
    if path.exists() and not replace:
        raise KeyFileError(f"{path} exists (asv keys rotate replaces a key and keeps the old one as .prev; "
                           f"--force overwrites)")
    if not path.parent.is_dir():
        raise KeyFileError(f"{path.parent}: no such folder")
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot write: {exc.strerror}") from None
    try:
        with os.fdopen(fd, "w") as f:
            f.write(key.hex() + "\n")
        os.chmod(tmp, 0o600)             # whatever the umask
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise KeyFileError(f"{path}: cannot write: {exc.strerror}") from None


def new_key(path: Path, *, force: bool = False) -> bytes:
    key = secrets.token_bytes(KEY_BYTES)
    write_key(path, key, replace=force)
    return key


def rotate_key(path: Path) -> tuple[bytes, bytes]:
    """(old, new): the new key in ``path``, the old one in ``path.prev``."""
    old = read_key(path)
    prev = path.with_name(path.name + ".prev")
    write_key(prev, old, replace=True)
    new = secrets.token_bytes(KEY_BYTES)
    write_key(path, new, replace=True)
    return old, new


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="asv keys", description="MAVLink 2 signing keys (mode 600 files of 64 hex "
                                 "digits): make, rotate, show a key's fingerprint")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p_new = sub.add_parser("new", help="write a fresh random key")
    p_new.add_argument("file", type=Path)
    p_new.add_argument("--force", action="store_true", help="overwrite an existing key file")
    p_rot = sub.add_parser("rotate", help="a fresh key in FILE, the previous one kept as FILE.prev")
    p_rot.add_argument("file", type=Path)
    p_show = sub.add_parser("show", help="the key's fingerprint and whether its file is private")
    p_show.add_argument("file", type=Path)
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0) and 2
    try:
        if args.cmd == "new":
            key = new_key(args.file, force=args.force)
            print(f"asv keys: wrote {args.file} (mode 600), fingerprint {fingerprint(key)}")
        elif args.cmd == "rotate":
            old, new = rotate_key(args.file)
            print(f"asv keys: {args.file} now holds {fingerprint(new)}; the previous key {fingerprint(old)} is in "
                  f"{args.file.name}.prev until every link (autopilot, sim, companions) has the new one")
        else:
            key = read_key(args.file)
            private = is_private(args.file)
            print(f"{args.file}: fingerprint {fingerprint(key)}, "
                  + ("private (mode 600)" if private else
                     f"READABLE BY OTHERS (mode {stat.S_IMODE(args.file.stat().st_mode):o}): chmod 600 {args.file}"))
            return 0 if private else 2
    except KeyFileError as exc:
        print(f"asv keys: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
