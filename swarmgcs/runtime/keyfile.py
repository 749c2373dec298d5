"""The signing key, read at the edge (issue 15 part 1): a passphrase file into a
:class:`~swarmgcs.mavlink.signing.SigningConfig`.

The file holds one line, the passphrase (8 to 64 printable ASCII characters; a final newline is
allowed); the key is its SHA-256, as MAVProxy's ``signing setup``, QGroundControl and Mission
Planner derive theirs, so the same passphrase keys the vehicles whichever of them provisioned
them. A bad file is one line naming it: ``FILE: signing key: what is wrong``.
"""

from __future__ import annotations

from pathlib import Path

from swarmgcs.errors import SigningKeyError, UsageError
from swarmgcs.mavlink.signing import SigningConfig, key_from_passphrase
from swarmgcs.mission.schema import Mission


def read_signing_key(path: Path) -> bytes:
    """The 32-byte key of the passphrase file ``path``; raises :class:`SigningKeyError`."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"{path}: signing key: cannot read it ({exc.strerror or exc})") from None
    not_text = f"{path}: signing key: not a text file (it holds one passphrase line, not raw key bytes)"
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        raise SigningKeyError(not_text) from None
    line = text.removesuffix("\n").removesuffix("\r")
    if not line.replace("\n", "").isprintable():
        raise SigningKeyError(not_text)
    if "\n" in line:
        n = line.count("\n") + 1
        raise SigningKeyError(f"{path}: signing key: {n} lines; the file holds one passphrase line")
    try:
        return key_from_passphrase(line)
    except ValueError as exc:
        raise SigningKeyError(f"{path}: signing key: {exc}") from None


def signing_from(
    mission: Mission,
    mission_path: Path | None,
    key_file: Path | None,
    require_signed: bool,
    provision: bool,
    now_unix_s: float,
) -> SigningConfig | None:
    """Signing as the command line (``key_file``, ``require_signed``, ``provision``) and the mission's
    ``signing:`` section (its ``key_file`` relative to the mission file) ask; None: unsigned."""
    section = mission.signing
    if key_file is None and section.key_file:
        base = mission_path.parent if mission_path is not None else Path()
        key_file = base / section.key_file
    require = require_signed or section.require_signed
    prov = provision or section.provision
    if key_file is None:
        if require or prov:
            flag = "--require-signed" if require else "--provision-signing"
            raise UsageError(f"{flag}: needs a key (--signing-key FILE or the mission's signing.key_file)")
        return None
    return SigningConfig(read_signing_key(key_file), now_unix_s, require_signed=require, provision=prov)
