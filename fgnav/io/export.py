"""Export a trajectory to KML (Google Earth, as the thesis's maps) and GPX.

Both are small XML documents written with :mod:`xml.etree` (atomic write). Heights: KML uses the ellipsoidal
height with ``altitudeMode=absolute`` (Google Earth treats it as above mean sea level: a geoid-height offset of
tens of metres is expected); GPX ``<ele>`` holds the ellipsoidal height as well, stated in the track's ``<desc>``.
"""

from __future__ import annotations

import datetime as _dt
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from ..constants import GPS_MINUS_UNIX_S, GPS_UTC_LEAP_S
from ..util import atomic_write_text

KML_NS = "http://www.opengis.net/kml/2.2"
GPX_NS = "http://www.topografix.com/GPX/1/1"

#: colours (aabbggrr for KML) per backend, so overlays are recognisable
KML_COLOURS = {"gnss": "ff0000ff", "ekf": "ff00ff00", "ekf-rts": "ff00aa00", "isam2": "ffff0000",
               "batch": "ffaa0000", "truth": "ffffffff"}


def _utc_iso(t_gps_s: float) -> str:
    unix = t_gps_s - GPS_MINUS_UNIX_S - GPS_UTC_LEAP_S
    return _dt.datetime.fromtimestamp(unix, _dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _decimate(traj: pd.DataFrame, max_points: int) -> pd.DataFrame:
    if len(traj) <= max_points:
        return traj
    step = int(np.ceil(len(traj) / max_points))
    return traj.iloc[::step]


def _write_xml(root: ET.Element, path: Path) -> Path:
    ET.indent(root)
    text = ET.tostring(root, encoding="unicode", xml_declaration=False)
    atomic_write_text(path, '<?xml version="1.0" encoding="UTF-8"?>\n' + text + "\n")
    return path


def write_kml(tracks: dict[str, pd.DataFrame], path: str | Path, max_points: int = 20000) -> Path:
    """Write one KML LineString per named trajectory (columns ``lat_deg, lon_deg, h_m``)."""
    ET.register_namespace("", KML_NS)
    kml = ET.Element(f"{{{KML_NS}}}kml")
    doc = ET.SubElement(kml, f"{{{KML_NS}}}Document")
    ET.SubElement(doc, f"{{{KML_NS}}}name").text = Path(path).stem
    for name, traj in tracks.items():
        style = ET.SubElement(doc, f"{{{KML_NS}}}Style", id=f"s-{name}")
        ls = ET.SubElement(style, f"{{{KML_NS}}}LineStyle")
        ET.SubElement(ls, f"{{{KML_NS}}}color").text = KML_COLOURS.get(name, "ff00ffff")
        ET.SubElement(ls, f"{{{KML_NS}}}width").text = "2"
        pm = ET.SubElement(doc, f"{{{KML_NS}}}Placemark")
        ET.SubElement(pm, f"{{{KML_NS}}}name").text = name
        ET.SubElement(pm, f"{{{KML_NS}}}styleUrl").text = f"#s-{name}"
        line = ET.SubElement(pm, f"{{{KML_NS}}}LineString")
        ET.SubElement(line, f"{{{KML_NS}}}altitudeMode").text = "absolute"
        t = _decimate(traj, max_points)
        ok = np.isfinite(t[S.LAT].to_numpy()) & np.isfinite(t[S.LON].to_numpy())
        t = t.loc[ok]
        ET.SubElement(line, f"{{{KML_NS}}}coordinates").text = " ".join(
            f"{lo:.9f},{la:.9f},{h:.3f}" for la, lo, h in zip(t[S.LAT], t[S.LON], t[S.H]))
    return _write_xml(kml, Path(path))


def write_gpx(tracks: dict[str, pd.DataFrame], path: str | Path, max_points: int = 20000) -> Path:
    """Write one GPX track per named trajectory; times are UTC from the GPS ``t_s`` (GPS−UTC = 18 s)."""
    ET.register_namespace("", GPX_NS)
    gpx = ET.Element(f"{{{GPX_NS}}}gpx", version="1.1", creator="fgnav")
    for name, traj in tracks.items():
        trk = ET.SubElement(gpx, f"{{{GPX_NS}}}trk")
        ET.SubElement(trk, f"{{{GPX_NS}}}name").text = name
        ET.SubElement(trk, f"{{{GPX_NS}}}desc").text = "ele = WGS84 ellipsoidal height [m]"
        seg = ET.SubElement(trk, f"{{{GPX_NS}}}trkseg")
        t = _decimate(traj, max_points)
        for ts, la, lo, h in zip(t[S.T], t[S.LAT], t[S.LON], t[S.H]):
            if not (np.isfinite(la) and np.isfinite(lo)):
                continue
            pt = ET.SubElement(seg, f"{{{GPX_NS}}}trkpt", lat=f"{la:.9f}", lon=f"{lo:.9f}")
            ET.SubElement(pt, f"{{{GPX_NS}}}ele").text = f"{h:.3f}"
            if ts > 1e8:  # a GPS time, not a device clock
                ET.SubElement(pt, f"{{{GPX_NS}}}time").text = _utc_iso(float(ts))
    return _write_xml(gpx, Path(path))
