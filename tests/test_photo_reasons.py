"""Why a photo is skipped (issue 28, items 2 and 3): data after a whole image is legal,
a scan cut short is truncated, a file that is not a JPEG says what it starts with.

The JPEGs are written here by Pillow (real encoders: baseline, progressive, with restart
markers), then given the trailers cameras write or cut short; one set is made from a real
DJI Phantom 4 Pro photo of ../shared/data (skipped when that folder is absent).
"""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from mission.errors import InputFileError, MissionError
from mission.logs import read_photos, read_source
from mission.logs.jpeg import (NotJpegError, TruncatedJpegError, image_end, not_jpeg_reason,
                               trailer_bytes)
from tests import log_writers as lw
from tests.helpers import REPO, shared, small_demo

LAT0, LON0, GROUND_M = 40.2676, -111.6296, 1460.0
NOT_JPEG = 'not a JPEG (starts with 68 65 6C 6C 6F 0A "hello.", not FF D8 FF)'
NO_GPS = "no GPS position in its tags"

# What cameras store after the image's EOI. None ends in FF D9, which the old check wanted.
RNG = np.random.default_rng(28)
TRAILERS = {
    # DJI R-JPEG: a raw 16-bit thermal frame follows the visible image
    "dji_thermal": RNG.integers(0, 2**16, 640 * 512, dtype=np.uint16).tobytes() + b"\x01\x02",
    # Google motion photo: an MP4 (ftyp box, then mdat) after the JPEG
    "motion_photo": (b"\x00\x00\x00\x18ftypmp42\x00\x00\x00\x00mp42isom"
                     + b"\x00\x01\x00\x08mdat" + RNG.bytes(65536)),
    # Samsung: tagged blocks closed by a "SEFT" footer
    "samsung": b"\x00\x00\x01\x0aMotion_Data" + RNG.bytes(4096) + b"\x10\x00\x00\x00SEFT",
    "zero_padding": b"\x00" * 8192,
}


def textured(width=160, height=120, **save) -> bytes:
    """A noisy image encoded by Pillow: a scan long enough to hold stuffed FF 00 bytes."""
    from PIL import Image
    px = np.random.default_rng(7).integers(0, 256, (height, width, 3), dtype=np.uint8)
    buf = io.BytesIO()
    Image.fromarray(px).save(buf, "JPEG", quality=90, **save)
    return buf.getvalue()


def scan_start(data: bytes) -> int:
    """Offset of the first SOS marker (the images here carry no FF DA inside a segment)."""
    return data.index(b"\xff\xda")


ENCODINGS = {"baseline": {}, "progressive": {"progressive": True},
             "restarts": {"restart_marker_blocks": 4}, "optimized": {"optimize": True}}


@pytest.mark.parametrize("encoding", sorted(ENCODINGS))
def test_the_walk_ends_at_the_encoders_last_byte(encoding):
    data = textured(**ENCODINGS[encoding])
    assert b"\xff\x00" in data[scan_start(data):]  # stuffed bytes to step over
    if encoding == "restarts":
        assert re.search(rb"\xff[\xd0-\xd7]", data)
    assert image_end(data) == len(data)


@pytest.mark.parametrize("trailer", sorted(TRAILERS))
def test_data_after_a_whole_image_is_counted_not_called_truncated(trailer, tmp_path):
    img = tmp_path / "x.jpg"
    img.write_bytes(textured(progressive=True) + TRAILERS[trailer])
    assert trailer_bytes(img) == len(TRAILERS[trailer])


def test_an_eoi_inside_a_thumbnail_is_not_the_images_end(tmp_path):
    """A file cut right after its EXIF thumbnail ends with FF D9 (what the old check
    looked for), yet holds no image: the thumbnail is inside an APP1 segment."""
    thumb = textured(16, 12)
    app1 = b"\xff\xe1" + (2 + 6 + len(thumb)).to_bytes(2, "big") + b"Exif\x00\x00" + thumb
    data = textured()
    img = tmp_path / "cut_after_thumb.jpg"
    img.write_bytes(data[:2] + app1)
    assert img.read_bytes().endswith(b"\xff\xd9")
    with pytest.raises(TruncatedJpegError, match="between two segments"):
        trailer_bytes(img)
    whole = tmp_path / "whole.jpg"
    whole.write_bytes(data[:2] + app1 + data[2:])
    assert trailer_bytes(whole) == 0


def test_a_cut_scan_is_truncated_even_with_zero_padding(tmp_path):
    data = textured()
    cut = (scan_start(data) + len(data)) // 2
    img = tmp_path / "cut.jpg"
    img.write_bytes(data[:cut] + b"\x00" * 4096)  # a card's zeroed sectors after a cut
    with pytest.raises(TruncatedJpegError) as got:
        trailer_bytes(img)
    assert str(got.value) == (f"{img}: truncated JPEG (the file ends at byte {cut + 4096} "
                              f"inside the image data, before the end-of-image marker)")


def test_a_cut_segment_names_the_segment(tmp_path):
    data = textured()
    dqt = data.index(b"\xff\xdb")
    img = tmp_path / "cut_header.jpg"
    img.write_bytes(data[:dqt + 10])
    with pytest.raises(TruncatedJpegError, match=r"inside its FF DB \(DQT\) segment"):
        trailer_bytes(img)


def test_not_a_jpeg_says_what_it_starts_with(tmp_path):
    fake = tmp_path / "fake.jpg"
    fake.write_bytes(b"hello\n")
    with pytest.raises(NotJpegError) as got:
        trailer_bytes(fake)
    assert str(got.value) == f"{fake}: {NOT_JPEG}"
    assert isinstance(got.value, InputFileError) and isinstance(got.value, MissionError)
    png = not_jpeg_reason(b"\x89PNG\r\n\x1a\n\x00\x00")
    assert png == 'not a JPEG (starts with 89 50 4E 47 0D 0A 1A 0A ".PNG....", not FF D8 FF)'


def trailer_folder(tmp_path):
    """The issue's cases side by side, beside two good photos: two DJI-like photos with
    trailers (one without GPS tags), a trailer-free JPEG whose scan is cut, a fake."""
    folder = tmp_path / "photos"
    folder.mkdir()
    for k in range(2):
        lw.write_jpeg(folder / f"IMG_{k:04d}.jpg", LAT0 + 1e-5 * k, LON0, GROUND_M + 30.0,
                      offset="+00:00")
    lw.write_jpeg(folder / "DJI_NOGPS.jpg", offset="+00:00")
    lw.write_jpeg(folder / "DJI_GPS.jpg", LAT0, LON0 + 1e-5, GROUND_M + 30.0, offset="+00:00")
    for name in ("DJI_NOGPS.jpg", "DJI_GPS.jpg"):
        p = folder / name
        p.write_bytes(p.read_bytes() + TRAILERS["dji_thermal"])
    good = (folder / "IMG_0000.jpg").read_bytes()
    cut = (scan_start(good) + len(good)) // 2
    (folder / "CUT.jpg").write_bytes(good[:cut])
    (folder / "fake.jpg").write_bytes(b"hello\n")
    return folder, cut


def test_three_cases_three_reasons_in_a_folder(tmp_path):
    folder, cut = trailer_folder(tmp_path)
    log = read_photos(folder)
    assert sorted(p.name for p in log.poses) == ["DJI_GPS.jpg", "IMG_0000.jpg", "IMG_0001.jpg"]
    notes = [n for n in log.notes if n.endswith(": skipped")]
    assert notes == [
        f"CUT.jpg: truncated JPEG (the file ends at byte {cut} inside the image data, "
        f"before the end-of-image marker): skipped",
        f"DJI_NOGPS.jpg: {NO_GPS}: skipped",
        f"fake.jpg: {NOT_JPEG}: skipped"]
    assert log.notes[0] == ("6 photos read, 3 skipped (1 truncated, 1 without a position, "
                            "1 not a JPEG), 0 with attitude from tags, 3 assumed nadir")


def test_the_reasons_reach_the_console_one_line_each(tmp_path):
    folder, cut = trailer_folder(tmp_path)
    r = subprocess.run([sys.executable, "-m", "flyplan", "rescore", str(folder), "--site",
                        str(small_demo(tmp_path)), "--json", "--out", str(tmp_path / "rs")],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["photos_taken"] == 3
    assert "Traceback" not in r.stderr
    lines = r.stderr.splitlines()
    for name, why in (("CUT.jpg", "truncated JPEG (the file ends at byte"),
                      ("DJI_NOGPS.jpg", NO_GPS), ("fake.jpg", NOT_JPEG)):
        assert sum(f"{name}: {why}" in line for line in lines) == 1, (name, r.stderr)


def test_one_photo_without_gps_says_so(tmp_path):
    img = lw.write_jpeg(tmp_path / "DJI_0001.jpg", offset="+00:00")
    img.write_bytes(img.read_bytes() + TRAILERS["motion_photo"])
    log = read_source(img)
    assert not log.poses and f"DJI_0001.jpg: {NO_GPS}" in log.notes


# --- from a real DJI photo ------------------------------------------------------------
def real_dji_jpeg(tmp_path, keep_gps: bool) -> tuple:
    """A JPEG of a real DJI Phantom 4 Pro photo's pixels and its own XMP (the drone-dji
    gimbal and altitude tags, and GpsLatitude/GpsLongtitude unless ``keep_gps`` is off),
    with a DJI thermal-style trailer; and the photo's row of the SfM oracle."""
    from PIL import Image
    tif = shared("photos", "tuniu_dji", "images", "100_0005_0018.tif")
    with Image.open(tif) as im:
        xmp = im.info["xmp"]
        px = im.convert("RGB")
    if isinstance(xmp, bytes):
        xmp = xmp.decode("utf-8")
    if not keep_gps:
        xmp, n = re.subn(r'\s*drone-dji:GpsL(atitude|ongtitude)="[^"]*"', "", xmp)
        assert n == 2
    out = tmp_path / ("DJI_0018.jpg" if keep_gps else "DJI_0018_NOGPS.jpg")
    px.save(out, "JPEG", quality=92, xmp=xmp.encode("utf-8"))
    out.write_bytes(out.read_bytes() + TRAILERS["dji_thermal"])
    oracle = shared("photos", "tuniu_dji", "io", "odm_lla_rpy.csv").read_text().splitlines()
    row = next(r.split() for r in oracle if r.startswith("100_0005_0018.tif"))
    return out, float(row[1]), float(row[2]), float(row[3])


def test_a_real_dji_photo_with_a_trailer_is_read(tmp_path):
    img, lat, lon, alt = real_dji_jpeg(tmp_path, keep_gps=True)
    assert trailer_bytes(img) == len(TRAILERS["dji_thermal"])
    pose = read_source(img).poses[0]
    assert pose.lat_deg == pytest.approx(lat, abs=1e-7)
    assert pose.lon_deg == pytest.approx(lon, abs=1e-7)
    assert pose.alt_amsl_m == pytest.approx(alt, abs=0.01)
    assert pose.elevation_deg == pytest.approx(-60.0, abs=0.01) and "gimbal" in pose.source


def test_a_real_dji_photo_without_gps_is_told_so(tmp_path):
    """The issue's two DJI photos: whole images with trailers and no GPS tags."""
    real_dji_jpeg(tmp_path, keep_gps=True)
    img, *_ = real_dji_jpeg(tmp_path, keep_gps=False)
    assert trailer_bytes(img) == len(TRAILERS["dji_thermal"])
    log = read_photos(tmp_path)
    assert [p.name for p in log.poses] == ["DJI_0018.jpg"]
    assert f"DJI_0018_NOGPS.jpg: {NO_GPS}: skipped" in log.notes
    assert log.notes[0].startswith("2 photos read, 1 skipped (1 without a position)")
