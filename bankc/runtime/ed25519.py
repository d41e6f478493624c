"""Ed25519 public keys that cannot be trusted, found with the curve's own arithmetic (RFC 8032).

The signature itself is verified by pyca/cryptography (OpenSSL), which accepts any point
encoding that decodes: the identity point ``01 00 .. 00`` is such a key, and the signature
``R = identity, S = 0`` verifies *every* message under it (so do the other seven points of
small order, with their own forged signatures). :func:`key_problem` refuses them before a
key is trusted or a bank's signing key is believed:

* the encoding must be canonical: y < p, and not x = 0 with the sign bit set;
* it must decode to a point of the curve -x^2 + y^2 = 1 + d x^2 y^2 (RFC 8032, 5.1.3);
* the point must not be of small order (8 P = identity: the eight points of the curve's
  torsion subgroup, libsodium's ``ge25519_has_small_order`` list) and must lie in the
  prime-order subgroup (L P = identity; a genuine key, a * B, always does).

Pure Python integers, no dependency: the flight runtime imports it with every bank load.
"""

from __future__ import annotations

__all__ = ["key_problem", "scalar_problem", "P", "L"]

#: The field prime 2^255 - 19 and the order of the base point's subgroup.
P = 2**255 - 19
L = 2**252 + 27742317777372353535851937790883648493
_D = -121665 * pow(121666, P - 2, P) % P
_SQRT_M1 = pow(2, (P - 1) // 4, P)
_IDENTITY = (0, 1, 1, 0)  # extended coordinates (X, Y, Z, T)


def _add(a, b):
    """Point addition in extended coordinates (RFC 8032, 5.1.4; complete: also doubles)."""
    x1, y1, z1, t1 = a
    x2, y2, z2, t2 = b
    A = (y1 - x1) * (y2 - x2) % P
    B = (y1 + x1) * (y2 + x2) % P
    C = 2 * t1 * t2 * _D % P
    D = 2 * z1 * z2 % P
    E, F, G, H = B - A, D - C, D + C, B + A
    return (E * F % P, G * H % P, F * G % P, E * H % P)


def _times(k: int, point):
    out = _IDENTITY
    while k:
        if k & 1:
            out = _add(out, point)
        point = _add(point, point)
        k >>= 1
    return out


def _is_identity(point) -> bool:
    x, y, z, _ = point
    return x % P == 0 and (y - z) % P == 0


def _decode(raw: bytes):
    """The point of a 32-byte encoding, or the reason it is none (RFC 8032, 5.1.3)."""
    n = int.from_bytes(raw, "little")
    sign, y = n >> 255, n & ((1 << 255) - 1)
    if y >= P:
        return None, f"not a canonical encoding (y = p + {y - P} is not reduced mod p)"
    u, v = (y * y - 1) % P, (_D * y * y + 1) % P
    x = u * pow(v, 3, P) * pow(u * pow(v, 7, P), (P - 5) // 8, P) % P
    if v * x * x % P == (-u) % P:
        x = x * _SQRT_M1 % P
    elif v * x * x % P != u:
        return None, "not a point of the curve (no x for this y)"
    if x == 0 and sign:
        return None, "not a canonical encoding (x = 0 with the sign bit set)"
    if x & 1 != sign:
        x = P - x
    return (x, y, 1, x * y % P), None


def key_problem(raw: bytes) -> str | None:
    """Why the 32 raw bytes ``raw`` are no Ed25519 public key to trust, or None if they are one.

    Parameters
    ----------
    raw : bytes
        The key's encoding (RFC 8032: y little-endian, the sign of x in the top bit).

    Returns
    -------
    str or None
        "not 32 bytes", a non-canonical or off-curve encoding, a point of small order
        (naming its order: it verifies forged signatures), or a point outside the
        prime-order subgroup.
    """
    if len(raw) != 32:
        return f"not 32 bytes ({len(raw)})"
    point, why = _decode(raw)
    if point is None:
        return why
    for order in (1, 2, 4, 8):
        if _is_identity(_times(order, point)):
            return (f"a point of small order {order} (the {'identity' if order == 1 else 'torsion'} "
                    "point: signatures forged without any private key verify under it)")
    if not _is_identity(_times(L, point)):
        return "not in the prime-order subgroup (a torsion component: no private key gives it)"
    return None


def scalar_problem(signature: bytes) -> str | None:
    """Why a 64-byte signature's S is not canonical (S >= L: a malleable copy), or None."""
    s = int.from_bytes(signature[32:], "little")
    return None if s < L else "S is not reduced mod L (a malleable signature)"
