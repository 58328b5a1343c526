"""Intensity and DoP planes from a stairsense dump, as the Rust detector computes them.

The conventions are the daemon's (src/polar, FIELD-NOTES §3) and src/detect/fusion.rs:
superpixel demosaic (one 2×2 cell → one pixel, 1224×1024 from 2448×2048),
s0 = (I0+I45+I90+I135)/2, s1 = I0−I90, s2 = I45−I135, DoP = √(s1²+s2²)/s0 ∈ [0, 1],
intensity = s0/2. The detector's planes are normalised:
    intensity_n = intensity / max_code,    dop_n = min(DoP / DOP_FULL_SCALE, 1)
and area-resampled to the letterbox content size before fusion (fusion is per pixel).
"""
import json

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

# Must equal stairsense::detect::fusion::DOP_FULL_SCALE.
DOP_FULL_SCALE = 0.25
PFNC_MONO8, PFNC_MONO12, PFNC_MONO12P = 0x01080001, 0x01100005, 0x010C0047


def unpack(data: bytes, width: int, height: int, pfnc: int):
    """Raw payload → (u16 codes [h, w], bits)."""
    buf = np.frombuffer(bytes(data), dtype=np.uint8)
    if pfnc == PFNC_MONO8:
        return buf.reshape(height, width).astype(np.uint16), 8
    if pfnc == PFNC_MONO12:
        return buf.view("<u2").reshape(height, width), 12
    if pfnc == PFNC_MONO12P:
        # GenICam Mono12p: two pixels in three bytes, LSB first.
        b = buf.reshape(-1, 3).astype(np.uint16)
        p0 = b[:, 0] | ((b[:, 1] & 0x0F) << 8)
        p1 = (b[:, 1] >> 4) | (b[:, 2] << 4)
        return np.stack([p0, p1], axis=1).reshape(height, width), 12
    raise ValueError(f"pixel format 0x{pfnc:08X} not supported")


def planes_from_mosaic(codes: np.ndarray, bits: int, mosaic_deg):
    """Superpixel Stokes products: (intensity_n, dop) at half resolution, float32."""
    cells = {}
    for k, deg in enumerate(mosaic_deg):
        r, c = divmod(k, 2)
        cells[int(deg)] = codes[r::2, c::2].astype(np.float32)
    i0, i45, i90, i135 = cells[0], cells[45], cells[90], cells[135]
    s0 = (i0 + i45 + i90 + i135) / 2.0
    s1 = i0 - i90
    s2 = i45 - i135
    with np.errstate(divide="ignore", invalid="ignore"):
        dop = np.where(s0 > 0, np.sqrt(s1 * s1 + s2 * s2) / s0, 0.0)
    dop = np.clip(dop, 0.0, 1.0).astype(np.float32)
    intensity_n = np.clip((s0 / 2.0) / float((1 << bits) - 1), 0.0, 1.0).astype(np.float32)
    return intensity_n, dop


def content_size(width: int, height: int, imgsz: int):
    """Letterbox content size (w, h) for a square detector input of side imgsz."""
    r = min(imgsz / width, imgsz / height)
    return int(round(width * r)), int(round(height * r))


def detector_planes(intensity_n, dop, imgsz: int):
    """Area-resampled normalised planes at the letterbox content size: (dop_n, intensity_n)."""
    h, w = intensity_n.shape
    cw, ch = content_size(w, h, imgsz)
    i_r = cv2.resize(intensity_n, (cw, ch), interpolation=cv2.INTER_AREA)
    d_r = cv2.resize(np.minimum(dop / DOP_FULL_SCALE, 1.0), (cw, ch), interpolation=cv2.INTER_AREA)
    return d_r.astype(np.float32), i_r.astype(np.float32)


def iter_pol_frames(path: str):
    """Yields (frame_index, intensity_n, dop, truth_or_None) for each pol_left frame of a dump."""
    truths = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _s, _c, m in reader.iter_messages(topics=["/truth/frame"]):
            t = json.loads(m.data)
            truths[int(t["frame"])] = t
    with open(path, "rb") as f:
        reader = make_reader(f)
        factory = DecoderFactory()
        decoders = {}
        meta = None
        index = 0
        for schema, channel, message in reader.iter_messages(
                topics=["/pol_left/frame_meta", "/pol_left/image_raw"]):
            if channel.id not in decoders:
                decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
            d = decoders[channel.id](message.data)
            if channel.topic.endswith("frame_meta"):
                meta = d
                continue
            if meta is None or not meta.has_mosaic:
                raise ValueError(f"{path}: pol frame without mosaic metadata")
            codes, bits = unpack(d.data, meta.width, meta.height, meta.pfnc)
            inten, dop = planes_from_mosaic(codes, bits, list(meta.mosaic_deg))
            # Truth is keyed by the pol_left sequence number (= frame index in synthetic dumps).
            yield index, inten, dop, truths.get(int(meta.seq)), (meta.width, meta.height)
            index += 1
            meta = None
