"""Frame sizes from the sequence headers of MPEG-4 Part 2 and H.264 streams (private).

An inter-frame stream can change its frame size only where a new sequence header starts a
group of pictures: the video object layer (VOL) header of MPEG-4 Part 2 (XVID, DivX; ISO/IEC
14496-2, 6.2.3) or the sequence parameter set (SPS) of H.264 (ITU-T H.264, 7.3.2.1.1). Both
state the size in their first few dozen bytes, so :mod:`blendvision.video.framesize` reads it
from the packets without decoding a picture. A header this module cannot read to the end of
its size fields (a VOL of non-rectangular shape, a truncated SPS) gives None; the caller then
falls back to decoding the key frames with ffprobe.
"""

from __future__ import annotations

Size = tuple[int, int]

#: H.264 profiles whose SPS carries the chroma format, bit depths and scaling matrices.
_HIGH_PROFILES = {100, 110, 122, 244, 44, 83, 86, 118, 128, 138, 139, 134, 135}


class _Bits:
    """Big-endian bit reader (IndexError past the end)."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.pos = 0

    def u(self, n: int) -> int:
        value = 0
        for _ in range(n):
            byte = self.data[self.pos >> 3]
            value = (value << 1) | ((byte >> (7 - (self.pos & 7))) & 1)
            self.pos += 1
        return value

    def ue(self) -> int:
        """Exp-Golomb code, unsigned."""
        zeros = 0
        while self.u(1) == 0:
            zeros += 1
            if zeros > 31:
                raise ValueError("exp-Golomb code too long")
        return (1 << zeros) - 1 + self.u(zeros)

    def se(self) -> int:
        """Exp-Golomb code, signed."""
        k = self.ue()
        return (k + 1) // 2 if k % 2 else -(k // 2)


def _start_codes(data: bytes) -> list[int]:
    """Positions just after each ``00 00 01`` start code."""
    out, at = [], data.find(b"\x00\x00\x01")
    while at >= 0:
        out.append(at + 3)
        at = data.find(b"\x00\x00\x01", at + 3)
    return out


def mpeg4_vol_size(data: bytes) -> Size | None:
    """(width, height) from the first VOL header (start code ``00 00 01 2x``) in ``data``."""
    for at in _start_codes(data):
        if at < len(data) and 0x20 <= data[at] <= 0x2F:
            try:
                return _vol_size(_Bits(data[at + 1:at + 64]))
            except (IndexError, ValueError):
                return None
    return None


def _vol_size(b: _Bits) -> Size | None:
    b.u(1)  # random_accessible_vol
    b.u(8)  # video_object_type_indication
    verid = 1
    if b.u(1):  # is_object_layer_identifier
        verid = b.u(4)
        b.u(3)  # video_object_layer_priority
    if b.u(4) == 0xF:  # aspect_ratio_info: extended PAR
        b.u(16)
    if b.u(1):  # vol_control_parameters
        b.u(3)  # chroma_format, low_delay
        if b.u(1):  # vbv_parameters: 15+1+15+1+15+1+3+11+1+15+1 bits
            b.u(79)
    shape = b.u(2)
    if shape == 3 and verid != 1:
        b.u(4)  # video_object_layer_shape_extension
    if shape != 0:  # not rectangular: no size fields of this kind
        return None
    b.u(1)  # marker
    resolution = b.u(16)  # vop_time_increment_resolution
    b.u(1)  # marker
    if b.u(1):  # fixed_vop_rate
        b.u(max(1, (resolution - 1).bit_length()))
    if b.u(1) != 1:
        return None  # marker bit missing: not a VOL we read right
    width = b.u(13)
    if b.u(1) != 1:
        return None
    height = b.u(13)
    return (width, height) if width and height else None


def _unescape(nal: bytes) -> bytes:
    """The RBSP of a NAL unit: ``00 00 03`` emulation-prevention bytes removed."""
    return nal.replace(b"\x00\x00\x03", b"\x00\x00")


def h264_sps_size(data: bytes) -> Size | None:
    """(width, height) after cropping from the first SPS NAL unit (type 7) in Annex-B ``data``."""
    for at in _start_codes(data):
        if at < len(data) and data[at] & 0x1F == 7:
            end = data.find(b"\x00\x00\x01", at)
            try:
                return _sps_size(_Bits(_unescape(data[at + 1:end if end > 0 else len(data)])))
            except (IndexError, ValueError):
                return None
    return None


def _scaling_list(b: _Bits, size: int) -> None:
    last, nxt = 8, 8
    for _ in range(size):
        if nxt != 0:
            nxt = (last + b.se() + 256) % 256
        last = last if nxt == 0 else nxt


def _sps_size(b: _Bits) -> Size | None:
    profile = b.u(8)
    b.u(16)  # constraint flags, level_idc
    b.ue()  # seq_parameter_set_id
    chroma_format, separate_planes = 1, 0
    if profile in _HIGH_PROFILES:
        chroma_format = b.ue()
        if chroma_format == 3:
            separate_planes = b.u(1)
        b.ue()  # bit_depth_luma_minus8
        b.ue()  # bit_depth_chroma_minus8
        b.u(1)  # qpprime_y_zero_transform_bypass_flag
        if b.u(1):  # seq_scaling_matrix_present_flag
            for i in range(8 if chroma_format != 3 else 12):
                if b.u(1):
                    _scaling_list(b, 16 if i < 6 else 64)
    b.ue()  # log2_max_frame_num_minus4
    poc_type = b.ue()
    if poc_type == 0:
        b.ue()
    elif poc_type == 1:
        b.u(1)
        b.se()
        b.se()
        for _ in range(b.ue()):
            b.se()
    b.ue()  # max_num_ref_frames
    b.u(1)  # gaps_in_frame_num_value_allowed_flag
    width_mbs = b.ue() + 1
    height_units = b.ue() + 1
    frame_mbs_only = b.u(1)
    if not frame_mbs_only:
        b.u(1)  # mb_adaptive_frame_field_flag
    b.u(1)  # direct_8x8_inference_flag
    width, height = 16 * width_mbs, 16 * height_units * (2 - frame_mbs_only)
    if b.u(1):  # frame_cropping_flag
        left, right, top, bottom = b.ue(), b.ue(), b.ue(), b.ue()
        if separate_planes or chroma_format == 0:
            unit_x, unit_y = 1, 2 - frame_mbs_only
        else:
            unit_x = 2 if chroma_format in (1, 2) else 1
            unit_y = (2 if chroma_format == 1 else 1) * (2 - frame_mbs_only)
        width -= unit_x * (left + right)
        height -= unit_y * (top + bottom)
    return (width, height) if width > 0 and height > 0 else None
