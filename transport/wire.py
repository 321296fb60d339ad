"""Compact, versioned wire format for ViBIT messages (msgpack framing), signed by the sender:
the facade the rest of the code imports.

The byte-level format is docs/wire.md. The code behind this facade: ``wire_header`` (the
constants, :class:`Header`, the field checks, :func:`decode_header`, :func:`frame_bytes`),
``wire_quant`` (log quantisation: :func:`quantise`, :func:`qbits_for`), ``wire_bits`` (the
CODEC_LOG and CODEC_DELTA bit streams) and ``wire_codecs`` (:func:`encode`, :func:`decode`, the
CODEC_SYNC acknowledgements). Compiled code (the mass engine's byte count, the batch reader)
imports the kernels from those modules directly.

>>> import numpy as np
>>> from pherocom.agent.vibit import Message
>>> vals = np.array([[1e-5, 0.5], [0.25, 1.0]])
>>> buf = encode(Message(sender=3, counter=7, cell=(1, 0), x0=0, y0=0, values=vals), run="r1")
>>> h = decode_header(buf)
>>> (h.sender, h.epoch, h.counter, h.cell, h.w, h.h, h.run, h.codec, h.signature, len(buf))
(3, 0, 7, (1, 0), 2, 2, 'r1', 1, None, 35)
>>> m = decode(buf, header=h)
>>> bool(np.all(m.values <= vals) and np.allclose(m.values, vals, rtol=7.1e-4, atol=0))
True
>>> from pherocom.transport.auth import generate_keys
>>> signed = encode(Message(3, 7, (1, 0), 0, 0, vals), run="r1", epoch=2, signer=generate_keys([3])[3])
>>> hs = decode_header(signed)
>>> hs.freshness, len(signed) - len(buf), signed[:3].hex(), signed[hs.signed_len:hs.signed_len + 2].hex()
((2, 7), 65, 'dc0013', 'c440')
>>> decode_header(b"\\x93hello")
Traceback (most recent call last):
...
pherocom.transport.wire_header.WireError: not a msgpack frame (truncated or garbage)
"""

from .wire_codecs import decode, encode
from .wire_header import (CODEC_DELTA, CODEC_F32, CODEC_LOG, CODEC_SYNC, CODECS, MAX_ACKS, MAX_CELLS, MAX_EPOCH,
                          MAX_MESSAGE_BYTES, MAX_RUN_CHARS, SIGNATURE_BYTES, SIGNED_EXTRA_BYTES, WIRE_MAGIC, WIRE_VERSION,
                          Header, WireError, decode_header, frame_bytes)
from .wire_quant import (DEFAULT_QBITS, PSI_MAX, PSI_MIN, QBITS_MAX, QBITS_MIN, dequantise, log_step, max_rel_error,
                         qbits_for, quantise)

__all__ = ["CODECS", "CODEC_DELTA", "CODEC_F32", "CODEC_LOG", "CODEC_SYNC", "DEFAULT_QBITS", "MAX_ACKS", "MAX_CELLS",
           "MAX_EPOCH", "MAX_MESSAGE_BYTES", "MAX_RUN_CHARS", "PSI_MAX", "PSI_MIN", "QBITS_MAX", "QBITS_MIN",
           "SIGNATURE_BYTES", "SIGNED_EXTRA_BYTES", "WIRE_MAGIC", "WIRE_VERSION", "Header", "WireError", "decode",
           "decode_header", "dequantise", "encode", "frame_bytes", "log_step", "max_rel_error", "qbits_for", "quantise"]
