"""KML/GPX export: well-formed XML with every point, coordinates in the right order."""

import datetime
import xml.etree.ElementTree as ET

import numpy as np
import pandas as pd

from fgnav import schema as S
from fgnav.io.export import GPX_NS, KML_NS, write_gpx, write_kml

ATOL_DEG = 1e-9


def _track(n=50):
    t = 1.4e9 + np.arange(n, dtype=float)
    return pd.DataFrame({S.T: t, S.LAT: 35.0 + 1e-5 * np.arange(n), S.LON: 136.0 - 2e-5 * np.arange(n),
                         S.H: 40.0 + 0.1 * np.arange(n)})


def test_kml_coordinates_are_lon_lat_h(tmp_path):
    tr = _track()
    p = write_kml({"ekf": tr, "gnss": tr.iloc[::2]}, tmp_path / "t.kml")
    root = ET.parse(p).getroot()
    coords = root.findall(f".//{{{KML_NS}}}coordinates")
    assert len(coords) == 2
    pts = np.array([[float(v) for v in c.split(",")] for c in coords[0].text.split()])
    assert pts.shape == (50, 3)
    np.testing.assert_allclose(pts[:, 0], tr[S.LON], atol=ATOL_DEG)
    np.testing.assert_allclose(pts[:, 1], tr[S.LAT], atol=ATOL_DEG)
    np.testing.assert_allclose(pts[:, 2], tr[S.H], atol=1e-3)


def test_gpx_points_and_utc_times(tmp_path):
    tr = _track(10)
    p = write_gpx({"isam2": tr}, tmp_path / "t.gpx")
    root = ET.parse(p).getroot()
    pts = root.findall(f".//{{{GPX_NS}}}trkpt")
    assert len(pts) == 10
    assert abs(float(pts[3].get("lat")) - tr[S.LAT].iloc[3]) < ATOL_DEG
    # independent: GPS epoch 1980-01-06 + t - 18 leap seconds
    expected = (datetime.datetime(1980, 1, 6) + datetime.timedelta(seconds=1.4e9 - 18)).strftime("%Y-%m-%dT%H:%M:%S")
    assert pts[0].find(f"{{{GPX_NS}}}time").text.startswith(expected)
