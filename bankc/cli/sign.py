"""``bankc keygen``, ``bankc sign`` and ``bankc verify``: ed25519-signed banks (:mod:`bankc.compile.sign`).

Exit codes: 0 done; 2 bad input (a bank that does not load, an unusable key, an output
path refused, no valid signature by a trusted key, ``cryptography`` not installed); 1 the
signed bank could not be written, or another process changed the bank meanwhile (a
concurrent ``bankc sign``: the message says so).
"""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from bankc.cli._app import app


def _fail(message: str, code: int = 2):
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


@app.command("keygen")
def keygen_command(
    private: Path = typer.Argument(..., help="Private key file to write (PEM, mode 0600); the public "
                                   "key goes to PRIVATE.pub (one OpenSSH line)."),
    force: bool = typer.Option(False, "--force", help="Replace existing key files."),
):
    """Make an ed25519 key pair for bankc sign (keep the private key off the vehicle)."""
    from bankc.compile.sign import generate_key

    try:
        priv, pub, fp = generate_key(private, force=force)
    except ImportError as exc:
        _fail(str(exc))
    except FileExistsError as exc:
        _fail(f"{exc.filename} exists; --force replaces it")
    except OSError as exc:
        _fail(f"cannot write {exc.filename or private}: {exc.strerror or exc}")
    typer.echo(f"wrote {priv} (private, keep it secret) and {pub} (public); key {fp}")


@app.command("sign")
def sign_command(
    bank: Path = typer.Argument(..., help="Bank file (.h5) to sign; it must load."),
    key: Path = typer.Option(..., "--key", "-k", help="ed25519 private key (PEM PKCS#8 or OpenSSH)."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Write the signed bank here "
                                          "(default: replace BANK)."),
):
    """Sign BANK with an ed25519 key: content digest, format version and provenance. Every
    reader then refuses the bank if any of them changes, and load_bank(path, trust=PUBLIC_KEY)
    refuses any bank that key did not sign."""
    from bankc.compile.sign import sign_bank
    from bankc.errors import (
        BankConflictError,
        BankcValueError,
        BankError,
        BankWriteError,
        ConfigError,
    )

    try:
        res = sign_bank(bank, key, output)
    except ImportError as exc:
        _fail(str(exc))
    except BankConflictError as exc:
        _fail(str(exc), 1)
    except (BankError, BankcValueError) as exc:
        _fail(str(exc))
    except ConfigError as exc:
        _fail(f"--output: {exc.message}")
    except BankWriteError as exc:
        _fail(f"cannot write the signed bank to {exc.filename!r}: {exc.strerror}; the file there is "
              "unchanged", 1)
    typer.echo(f"signed {res.path} with key {res.key_fingerprint}; content digest {res.content_digest}")


@app.command("verify")
def verify_command(
    bank: Path = typer.Argument(..., help="Bank file (.h5)."),
    trust: List[Path] = typer.Option(..., "--trust", "-t", help="Trusted ed25519 public key file "
                                     "(OpenSSH or PEM); repeat for several."),
):
    """Load BANK as the flight runtime does with trusted keys: exit 0 if one of them signed it
    and it loads, else exit 2 with one line naming the reason."""
    from bankc.errors import BankcValueError, BankError
    from bankc.runtime.read import load_bank_signed

    try:
        b, sig = load_bank_signed(bank, trust=list(trust))
    except ImportError as exc:
        _fail(str(exc))
    except (BankError, BankcValueError) as exc:
        _fail(str(exc))
    typer.echo(f"verified {bank}: signed by the trusted key {sig.key} (of {len(trust)} given), loads; "
               f"content digest {b.content_digest}")
