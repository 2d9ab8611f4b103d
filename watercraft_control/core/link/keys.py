"""The shore link's shared secret: a passphrase in a file of its own, readable by its owner only.

MAVLink 2 signing uses a 32-byte secret key.  Ground stations derive it from a passphrase
as the SHA-256 of its UTF-8 bytes (MAVProxy's ``signing setup`` / ``signing key``, and
QGroundControl's signing key field do the same), so the key file holds the passphrase and
the same file, copied to the boat and the shore laptop, also configures a standard ground
station.  ``watercraft shore keygen`` writes one with 256 random bits.
"""

from dataclasses import dataclass
from dataclasses import field
import hashlib
import os
from pathlib import Path
import secrets
import stat

KEY_FILE_MODE = 0o600
MIN_PASSPHRASE_CHARS = 16
DEFAULT_KEY_FILE = '~/.config/watercraft/shore_link.key'


class KeyFileError(ValueError):
    """A key file that is missing, unreadable, too open or malformed (the message says how)."""


def secret_from_passphrase(passphrase):
    """The 32-byte MAVLink 2 signing key of ``passphrase``: SHA-256 of its UTF-8 bytes."""
    return hashlib.sha256(passphrase.encode('utf-8')).digest()


def new_passphrase():
    """A fresh passphrase with 256 random bits (URL-safe base64, 43 characters)."""
    return secrets.token_urlsafe(32)


@dataclass(frozen=True)
class LinkKey:
    """The secret of the link: ``passphrase`` (hidden in repr) and its 32-byte ``secret``."""

    passphrase: str = field(repr=False)
    secret: bytes = field(repr=False, default=b'')

    def __post_init__(self):
        if len(self.passphrase) < MIN_PASSPHRASE_CHARS:
            raise KeyFileError(f'a passphrase needs at least {MIN_PASSPHRASE_CHARS} '
                               f'characters, got {len(self.passphrase)}')
        if not self.secret:
            object.__setattr__(self, 'secret', secret_from_passphrase(self.passphrase))
        if len(self.secret) != 32:
            raise KeyFileError('a MAVLink 2 signing key has 32 bytes')

    @property
    def fingerprint(self):
        """Eight hex digits that tell two copies of a key apart without showing it."""
        return hashlib.sha256(b'watercraft fingerprint' + self.secret).hexdigest()[:8]


def default_key_path():
    return Path(os.path.expanduser(os.environ.get('WATERCRAFT_LINK_KEY', DEFAULT_KEY_FILE)))


def write_key_file(path, passphrase=None, overwrite=False):
    """Write a key file with mode 0600 (its folder 0700 when created); return its LinkKey.

    Parameters
    ----------
    path : str or Path
    passphrase : str, optional
        Default: ``new_passphrase()``.
    overwrite : bool
        Replace an existing file (otherwise that is an error: a second ``keygen`` must not
        silently lock the boat out).

    Raises
    ------
    KeyFileError
        The file exists (and not ``overwrite``) or cannot be written.
    """
    path = Path(os.path.expanduser(str(path)))
    key = LinkKey(passphrase or new_passphrase())
    try:
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
        fd = os.open(path, flags, KEY_FILE_MODE)
    except FileExistsError:
        raise KeyFileError(f'{path} exists; keep it (copy it to the other laptop) or give '
                           '--force to replace it') from None
    except OSError as exc:
        raise KeyFileError(f'cannot write {path}: {exc.strerror}') from None
    with os.fdopen(fd, 'w', encoding='utf-8') as stream:
        os.fchmod(stream.fileno(), KEY_FILE_MODE)
        stream.write('# watercraft shore link passphrase (MAVLink 2 signing key = SHA-256 of '
                     'it); keep this file 0600\n')
        stream.write(key.passphrase + '\n')
    return key


def load_key(path):
    """Read the LinkKey of a key file, refusing one that others may read.

    The passphrase is the first line that is neither empty nor a ``#`` comment.

    Raises
    ------
    KeyFileError
        Missing or unreadable file, group or other permission bits set, or no passphrase.
    """
    path = Path(os.path.expanduser(str(path)))
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        raise KeyFileError(f'no key file {path}: write one with `watercraft shore keygen` and '
                           'copy it to the other laptop') from None
    except OSError as exc:
        raise KeyFileError(f'cannot read {path}: {exc.strerror}') from None
    with os.fdopen(fd, 'r', encoding='utf-8') as stream:
        mode = stat.S_IMODE(os.fstat(stream.fileno()).st_mode)
        if mode & 0o077:
            raise KeyFileError(f'{path} has mode {mode:04o}: others could read the key; '
                               f'chmod 600 {path}')
        text = stream.read()
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith('#'):
            return LinkKey(line)
    raise KeyFileError(f'{path} holds no passphrase')
