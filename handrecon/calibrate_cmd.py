"""`handrecon calibrate`: collect board pairs from any stereo source, fit, write, preview."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import cv2
import numpy as np

from .board_detect import align_order, board_object_points, draw_corners, find_corners, parse_board
from .calib_io import StereoCalibration, save_calibration
from .calibration import CalibrationReport, CornerPair, calibrate_pairs
from .errors import CalibrationError, EndOfStream, HandreconError
from .progress import Progress
from .sources import open_stereo

# Live collection: a new pair must be this far (mean corner shift, fraction of the image
# diagonal) from every accepted one, and this long after the last, so the views differ
# in pose rather than repeat one.
LIVE_MIN_SHIFT = 0.08
LIVE_MIN_INTERVAL_S = 0.7


def _novel(corners: np.ndarray, accepted: list[np.ndarray], diagonal: float) -> bool:
    return all(np.mean(np.linalg.norm(corners - a, axis=1)) > LIVE_MIN_SHIFT * diagonal
               for a in accepted)


def collect_pairs(left: str, right: str, pattern: tuple[int, int], max_pairs: int = 40,
                  keep_images: bool = False):
    """Detect the board in every pair of the sources (files) or in well-spaced pairs (live).

    Returns (pairs, size, images, examined) where pairs are CornerPair with aligned corner
    order, size is (w, h) px and images maps pair name -> (left, right) when ``keep_images``.
    """
    pairs: list[CornerPair] = []
    images: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    size: tuple[int, int] | None = None
    examined = 0
    with open_stereo(left, right) as stereo:
        live = stereo.left.is_live or stereo.right.is_live
        total = None if live else stereo.left.frame_count
        last_accept = -1e9
        progress = Progress("live: board pairs" if live else "detecting corners", total=total)
        try:
            while True:
                try:
                    pair = stereo.read()
                except EndOfStream as end:
                    if getattr(end, "early", False):
                        print(f"warning: {end}", file=sys.stderr)
                    break
                examined += 1
                if pair.broken:
                    progress.update(examined, f"pair {pair.index}: unreadable")
                    continue
                size = pair.left.size
                if live and time.monotonic() - last_accept < LIVE_MIN_INTERVAL_S:
                    progress.update(examined, f"{len(pairs)} collected")
                    continue
                cl = find_corners(pair.left.image, pattern)
                cr = find_corners(pair.right.image, pattern) if cl is not None else None
                if cl is not None and cr is not None:
                    cr = align_order(cl, cr, pattern)
                    diagonal = float(np.hypot(*size))
                    if not live or _novel(cl, [p.left for p in pairs], diagonal):
                        name = f"pair_{pair.index:03d}"
                        pairs.append(CornerPair(name, cl, cr))
                        last_accept = time.monotonic()
                        if keep_images:
                            images[name] = (pair.left.image, pair.right.image)
                progress.update(examined, f"{len(pairs)} with the board in both views")
                if live and len(pairs) >= max_pairs:
                    break
        except KeyboardInterrupt:
            if not live:
                raise
            print(f"\nstopped collecting: {len(pairs)} pair(s)", file=sys.stderr)
        progress.close(f"{len(pairs)} with the board in both views")
    if size is None:
        raise CalibrationError(f"no readable frame pair in {left} / {right}")
    # Long videos give hundreds of near-identical views; an even spread is as good and fast.
    if not live and len(pairs) > max_pairs:
        keep = np.linspace(0, len(pairs) - 1, max_pairs).round().astype(int)
        pairs = [pairs[k] for k in keep]
    return pairs, size, images, examined


def write_previews(out_dir: Path, report: CalibrationReport, pattern: tuple[int, int],
                   images: dict[str, tuple[np.ndarray, np.ndarray]],
                   corners: dict[str, CornerPair]) -> list[Path]:
    """Per pair: both views with the detected corners; one rectified pair with guide lines."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    rejected = {name for name, _ in report.rejected}
    for name, (left, right) in images.items():
        cp = corners[name]
        tile = np.hstack([draw_corners(left, cp.left, pattern), draw_corners(right, cp.right, pattern)])
        tag = "REJECTED" if name in rejected else f"{report.per_pair_error.get(name, 0):.2f} px"
        cv2.putText(tile, f"{name}  {tag}", (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7,
                    (0, 0, 255) if name in rejected else (0, 200, 0), 2, cv2.LINE_AA)
        path = out_dir / f"{name}.png"
        cv2.imwrite(str(path), tile)
        written.append(path)
    if report.used:
        name = report.used[0]
        left, right = images[name]
        rect = rectify_pair(report.calibration, left, right)
        h, w = rect.shape[:2]
        for y in range(20, h, 32):
            cv2.line(rect, (0, y), (w - 1, y), (0, 255, 0), 1, cv2.LINE_AA)
        path = out_dir / "rectified.png"
        cv2.imwrite(str(path), rect)
        written.append(path)
    return written


def rectify_pair(calib: StereoCalibration, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Both views undistorted and rectified, side by side: (H, 2W, 3) uint8."""
    size = calib.size
    out = []
    for img, K, D, R, P in ((left, calib.K1, calib.D1, calib.R1, calib.P1),
                            (right, calib.K2, calib.D2, calib.R2, calib.P2)):
        mx, my = cv2.initUndistortRectifyMap(K, D, R, P, size, cv2.CV_32FC1)
        out.append(cv2.remap(img, mx, my, cv2.INTER_LINEAR))
    return np.hstack(out)


def calibrate_command(left: str, right: str, board: str, square: float, out: Path,
                      min_pairs: int = 8, preview: Path | None = None, max_pairs: int = 40) -> None:
    pattern = parse_board(board)
    if not square > 0:
        raise HandreconError(f"--square must be a positive length in mm, got {square}")
    if min_pairs < 3:
        raise HandreconError("--min-pairs must be at least 3")
    pairs, size, images, examined = collect_pairs(left, right, pattern, max_pairs=max_pairs,
                                                  keep_images=preview is not None)
    if not pairs:
        raise CalibrationError(
            f"no pair out of {examined} shows the whole {pattern[0]}x{pattern[1]} board in both views "
            "(check --board: it counts inner corners, e.g. a board of 10x7 squares is 9x6)")
    obj = board_object_points(pattern[0], pattern[1], square)
    report = calibrate_pairs(obj, pairs, size, min_pairs=min_pairs)
    calib = report.calibration
    calib.extra.update({"board_cols": pattern[0], "board_rows": pattern[1], "square_mm": float(square)})
    save_calibration(calib, out)
    print(f"pairs: {examined} examined, {len(pairs)} with the board in both views, "
          f"{len(report.used)} used, {len(report.rejected)} rejected")
    for name, why in report.rejected:
        print(f"  rejected {name}: {why}")
    print(f"RMS left {report.rms_left:.3f} px, right {report.rms_right:.3f} px, "
          f"stereo {report.rms_stereo:.3f} px")
    print(f"baseline {calib.baseline_mm:.2f} mm, mean rectified row error {report.row_error_px:.3f} px")
    print(f"wrote {out}")
    if preview is not None:
        written = write_previews(preview, report, pattern, images, {p.name: p for p in pairs})
        print(f"previews: {len(written)} image(s) in {preview}")

