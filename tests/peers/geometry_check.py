"""Independent implementations for the geometry tests: OpenCV's own projectPoints and
undistortPoints (opencv-python), and pymap3d's WGS84 conversions. Reads one JSON document on
stdin, writes one on stdout.

  geometry_check.py opencv   {"camera_matrix": [9], "distortion": [5], "points_in_cam": [[x,y,z]...], "pixels": [[u,v]...]}
                             -> {"projected": [[u,v]...], "rays": [[x/z, y/z]...]}
  geometry_check.py wgs84    {"home": {lat, lon, alt}, "points_ned_m": [[n,e,d]...]} -> {"wgs84": [[lat, lon, alt]...]}
"""

import json
import sys


def opencv(request):
    import cv2
    import numpy as np

    k = np.array(request["camera_matrix"], dtype=np.float64).reshape(3, 3)
    d = np.array(request["distortion"], dtype=np.float64)
    points = np.array(request["points_in_cam"], dtype=np.float64).reshape(-1, 1, 3)
    projected, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), k, d)
    pixels = np.array(request["pixels"], dtype=np.float64).reshape(-1, 1, 2)
    # OpenCV's default stops after 5 iterations; ask for convergence instead.
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    rays = cv2.undistortPointsIter(pixels, k, d, None, None, criteria)
    return {"projected": projected.reshape(-1, 2).tolist(), "rays": rays.reshape(-1, 2).tolist()}


def wgs84(request):
    import pymap3d

    home = request["home"]
    out = []
    for n, e, d in request["points_ned_m"]:
        lat, lon, alt = pymap3d.ned2geodetic(n, e, d, home["latitude_deg"], home["longitude_deg"], home["altitude_m"])
        out.append([float(lat), float(lon), float(alt)])
    return {"wgs84": out}


if __name__ == "__main__":
    handlers = {"opencv": opencv, "wgs84": wgs84}
    print(json.dumps(handlers[sys.argv[1]](json.load(sys.stdin))))
