"""Model signatures: who made a model, beside the sha256 that says it arrived whole.

The sha256 a model file ends with (its id, :attr:`~motionmesh.model_artifact.MeshModel.model_id`)
detects corruption, but anyone can re-seal a changed model. A signature is ed25519 over the id
(with a domain prefix, so that it signs nothing else), detached from the file: it travels in the
model's wire header (``signature``, ``signer``), in the model store's index and in a ``.sig``
file beside a model ``motionmesh learn --sign-key`` wrote, and the model file's format does not
change. A controller takes a model from the wire only if a key it trusts signed its id; a file
the operator names (``--model FILE``) is trusted as it is.

Keys: a private key is a PEM (PKCS#8) file, written with mode 0600; a public key is its 32 raw
bytes as 64 hex digits, in a ``.pub`` file or given as they are.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from motionmesh.atomic_file import write_atomic
from motionmesh.errors import ConfigError

#: What a signature signs: this prefix and the model id's 32 bytes.
DOMAIN = b"motionmesh-model-id-v1:"
_HEX = set("0123456789abcdef")


def _model_id_bytes(model_id: str) -> bytes:
    if not isinstance(model_id, str) or len(model_id) != 64 or not set(model_id) <= _HEX:
        raise ValueError(f"a model id is 64 hex digits, got {model_id!r:.80}")
    return DOMAIN + bytes.fromhex(model_id)


@dataclass(frozen=True)
class Signer:
    """A private key that signs model ids; ``public_hex`` is its public key."""

    _key: object
    public_hex: str

    def sign(self, model_id: str) -> dict:
        """The detached signature of ``model_id``: ``{"signer": public key hex, "signature": hex}``."""
        return {"signer": self.public_hex, "signature": self._key.sign(_model_id_bytes(model_id)).hex()}


def _public_hex(private_key) -> str:
    from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

    return private_key.public_key().public_bytes(Encoding.Raw, PublicFormat.Raw).hex()


def generate_keys(folder: str | os.PathLike, name: str = "motionmesh") -> tuple[Path, Path]:
    """A new key pair in ``folder`` (created): ``<name>.key`` (private, mode 0600) and
    ``<name>.pub`` (its public key, hex). An existing pair is never overwritten."""
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
    from cryptography.hazmat.primitives.serialization import Encoding, NoEncryption, PrivateFormat

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    private, public = folder / f"{name}.key", folder / f"{name}.pub"
    if private.exists() or public.exists():
        raise ConfigError(f"{private} or {public} exists already: keys are not overwritten (another name, or "
                          f"another folder)")
    key = Ed25519PrivateKey.generate()
    pem = key.private_bytes(Encoding.PEM, PrivateFormat.PKCS8, NoEncryption())
    descriptor = os.open(private, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(descriptor, "wb") as handle:
        handle.write(pem)
    write_atomic(public, _public_hex(key) + "\n")
    return private, public


def load_signer(path: str | os.PathLike) -> Signer:
    """The private key in ``path`` (PEM); a :class:`ConfigError` in one line otherwise."""
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
    from cryptography.hazmat.primitives.serialization import load_pem_private_key

    path = Path(path)
    try:
        key = load_pem_private_key(path.read_bytes(), password=None)
    except FileNotFoundError:
        raise ConfigError(f"signing key {path} not found (`motionmesh keys init DIR` makes one)") from None
    except (OSError, ValueError, TypeError) as exc:
        raise ConfigError(f"{path}: not an unencrypted PEM private key ({str(exc).splitlines()[0][:120]})") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise ConfigError(f"{path}: an ed25519 key is needed, got {type(key).__name__}")
    if os.name == "posix" and path.stat().st_mode & 0o077:
        raise ConfigError(f"{path}: a private key others may read (mode {path.stat().st_mode & 0o777:o}): chmod 600 it")
    return Signer(key, _public_hex(key))


def public_key(spec: str) -> str:
    """The public key ``spec`` names: 64 hex digits, or the path of a ``.pub`` file holding them."""
    text = spec.strip().lower()
    if len(text) != 64 or not set(text) <= _HEX:
        path = Path(spec)
        try:
            text = path.read_text().strip().lower()
        except FileNotFoundError:
            raise ConfigError(f"trusted key {spec!r}: neither 64 hex digits nor a public key file") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"trusted key {spec}: cannot be read ({exc})") from None
        if len(text) != 64 or not set(text) <= _HEX:
            raise ConfigError(f"{path}: a public key file holds 64 hex digits")
    return text


def check_signature(model_id: str, signature: dict | None, trusted: frozenset[str]) -> str | None:
    """None if a key of ``trusted`` signed ``model_id`` (``signature`` as :meth:`Signer.sign`
    gives it); else why not, in a few words."""
    from cryptography.exceptions import InvalidSignature
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

    if not isinstance(signature, dict) or not signature.get("signature"):
        return "unsigned"
    signer, value = signature.get("signer"), signature.get("signature")
    if not isinstance(signer, str) or signer not in trusted:
        return "signed by a key this controller does not trust"
    try:
        Ed25519PublicKey.from_public_bytes(bytes.fromhex(signer)).verify(bytes.fromhex(value),
                                                                         _model_id_bytes(model_id))
    except (InvalidSignature, ValueError, TypeError):
        return "its signature does not match its id (changed after it was signed)"
    return None


def signature_file(model_path: str | os.PathLike) -> Path:
    """Where a model file's detached signature lies: ``<file>.sig`` beside it."""
    return Path(f"{model_path}.sig")


def write_signature(model_path, signature: dict) -> Path:
    path = signature_file(model_path)
    write_atomic(path, json.dumps(signature, indent=1) + "\n")
    return path


def read_signature(model_path) -> dict | None:
    """The signature beside a model file, or None (none, or not one)."""
    path = signature_file(model_path)
    try:
        signature = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        return None
    return signature if isinstance(signature, dict) else None
