"""Image decoding of ``sensor_msgs/Image``, ``CompressedImage`` and ``compressedDepth``.

Colour becomes rgb8 (H, W, 3) uint8; depth keeps its unit: 16UC1 millimetres as uint16,
32FC1 metres as float32 (what the log stores and SLAM reads).
"""

from __future__ import annotations

import struct

import numpy as np

from replay.errors import VslamError

COLOR_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")



class ImageError(VslamError):
    """An image cannot be decoded (an unknown encoding, a broken payload)."""


def raw_array(msg, topic: str) -> np.ndarray:
    """The pixels of a ``sensor_msgs/Image`` as stored (no colour conversion), read by the
    log's own decoder (:func:`replay.log.messages.image_array`) once the data is checked."""
    from replay.log.messages import _IMAGE_ENCODINGS, image_array
    enc = str(msg.encoding)
    if enc not in COLOR_ENCODINGS + DEPTH_ENCODINGS:
        raise ImageError(f"{topic}: image encoding {enc!r} is not supported; supported: "
                         f"{', '.join(COLOR_ENCODINGS + DEPTH_ENCODINGS)}")
    dtype, ch = _IMAGE_ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    row = w * ch * dtype.itemsize
    if step < row or data.size < h * step - (step - row):
        raise ImageError(f"{topic}: image data of {data.size} bytes is too short for {w}x{h} {enc} "
                         f"(step {step})")
    if data.size < h * step:  # the last row without its padding
        data = np.concatenate([data, np.zeros(h * step - data.size, np.uint8)])
    return image_array(enc, int(msg.is_bigendian), h, w, step, data)


def to_rgb(a: np.ndarray, encoding: str) -> np.ndarray:
    """rgb8 from a decoded colour image of the given encoding (bgr8 from OpenCV's decoder)."""
    if encoding == "rgb8":
        return np.ascontiguousarray(a)
    import cv2  # its SIMD swaps channels several times faster than a strided numpy copy
    a = np.ascontiguousarray(a)
    if encoding == "bgr8":
        return cv2.cvtColor(a, cv2.COLOR_BGR2RGB)
    if encoding == "rgba8":
        return cv2.cvtColor(a, cv2.COLOR_RGBA2RGB)
    if encoding == "bgra8":
        return cv2.cvtColor(a, cv2.COLOR_BGRA2RGB)
    if encoding == "mono8":
        return cv2.cvtColor(a, cv2.COLOR_GRAY2RGB)
    raise ImageError(f"colour encoding {encoding!r} is not supported; supported: {', '.join(COLOR_ENCODINGS)}")


def color_image(msg, msgtype: str, topic: str) -> np.ndarray:
    """An rgb8 image from an Image or a CompressedImage (JPEG, PNG) message."""
    if msgtype.endswith("CompressedImage"):
        import cv2
        buf = np.asarray(msg.data, dtype=np.uint8)
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ImageError(f"{topic}: compressed image (format {msg.format!r}) does not decode")
        if img.dtype != np.uint8:
            raise ImageError(f"{topic}: compressed colour image is {img.dtype}, expected 8 bit")
        if img.ndim == 2:
            return to_rgb(img, "mono8")
        return to_rgb(img, "bgra8" if img.shape[2] == 4 else "bgr8")
    enc = str(msg.encoding)
    if enc not in COLOR_ENCODINGS:
        raise ImageError(f"{topic}: colour encoding {enc!r} is not supported; supported: "
                         f"{', '.join(COLOR_ENCODINGS)}")
    return to_rgb(raw_array(msg, topic), enc)


def depth_image(msg, msgtype: str, topic: str) -> np.ndarray:
    """Depth as uint16 millimetres or float32 metres, from an Image, a PNG CompressedImage or
    image_transport's ``compressedDepth`` (a 12-byte header, then a PNG)."""
    if msgtype.endswith("CompressedImage"):
        return _compressed_depth(msg, topic)
    enc = str(msg.encoding)
    if enc not in DEPTH_ENCODINGS:
        raise ImageError(f"{topic}: depth encoding {enc!r} is not a depth encoding; supported: 16UC1 "
                         f"(mm), 32FC1 (m), compressedDepth png")
    return raw_array(msg, topic)


def _compressed_depth(msg, topic: str) -> np.ndarray:
    import cv2
    fmt = str(msg.format)
    data = bytes(msg.data)
    if "compressedDepth" in fmt:
        enc = fmt.split(";")[0].strip()
        if "rvl" in fmt:
            raise ImageError(f"{topic}: compressedDepth RVL is not supported (only png)")
        if len(data) < 12:
            raise ImageError(f"{topic}: compressedDepth message of {len(data)} bytes has no header")
        _, qa, qb = struct.unpack("<iff", data[:12])
        img = cv2.imdecode(np.frombuffer(data[12:], np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None or img.dtype != np.uint16 or img.ndim != 2:
            raise ImageError(f"{topic}: compressedDepth payload is not a 16-bit single-channel PNG")
        if enc in ("16UC1", "mono16"):
            return img
        if enc == "32FC1":  # inverse depth, quantised: d = A / (v - B); 0 is no depth
            v = img.astype(np.float32)
            with np.errstate(divide="ignore"):
                out = np.where(img > 0, np.float32(qa) / (v - np.float32(qb)), np.float32(np.nan))
            return out.astype(np.float32)
        raise ImageError(f"{topic}: compressedDepth encoding {enc!r} is not a depth encoding; supported: "
                         f"16UC1, 32FC1")
    if "png" in fmt.lower():
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is not None and img.dtype == np.uint16 and img.ndim == 2:
            return img
    raise ImageError(f"{topic}: depth format {fmt!r} is not a depth encoding; supported: 16UC1 (mm), "
                     f"32FC1 (m), compressedDepth png")


def resize_color(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    import cv2
    w, h = size
    if img.shape[1] == w and img.shape[0] == h:
        return img
    shrink = w < img.shape[1] and h < img.shape[0]
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def resize_depth(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Nearest neighbour with pixel centres aligned (never a value between two surfaces)."""
    w, h = size
    H, W = img.shape
    if W == w and H == h:
        return img
    ys = np.minimum(((np.arange(h) + 0.5) * H / h).astype(np.int64), H - 1)
    xs = np.minimum(((np.arange(w) + 0.5) * W / w).astype(np.int64), W - 1)
    return np.ascontiguousarray(img[ys[:, None], xs[None, :]])
