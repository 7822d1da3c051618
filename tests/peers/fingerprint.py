"""The envelope's type fingerprint, as the wire schema names it (FNV-1a, 32 bits, of
`trackdrop::<Type>`): shared by the Python peers that read the envelope."""


def fnv1a32(text):
    h = 0x811C9DC5
    for b in text.encode():
        h ^= b
        h = (h * 0x01000193) & 0xFFFFFFFF
    return h
