"""Chessboard corner detection with sub-pixel refinement.

The classic quad detector refined by ``cornerSubPix`` (window sized from the board's
apparent square size) comes first: on rendered boards with known truth it lands within
0.03-0.08 px, where the sector-based detector alone gives 0.06-0.2 px. The sector-based
detector is the fallback for views the classic one misses (strong blur, uneven light,
real photos), and its corners go through the same refinement.
"""

from __future__ import annotations

import re

import cv2
import numpy as np

from .errors import HandreconError


def parse_board(text: str) -> tuple[int, int]:
    """'9x6' -> (9, 6) inner corners (columns, rows)."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX*,]\s*(\d+)\s*", text or "")
    if not m:
        raise HandreconError(f"--board must look like 9x6 (inner corners), got {text!r}")
    cols, rows = int(m.group(1)), int(m.group(2))
    if cols < 3 or rows < 3:
        raise HandreconError(f"--board {text}: need at least 3x3 inner corners")
    if cols == rows:
        # A square pattern has a 90-degree ambiguity: views cannot be ordered consistently.
        raise HandreconError(f"--board {text}: use a board with different corner counts (e.g. 9x6)")
    return cols, rows


def board_object_points(cols: int, rows: int, square: float) -> np.ndarray:
    """(cols*rows, 3) mm: the board's inner corners in its own plane, OpenCV's order."""
    j, i = np.mgrid[0:rows, 0:cols]
    return np.stack([i.ravel() * square, j.ravel() * square, np.zeros(i.size)], axis=1).astype(float)


def _to_gray(image: np.ndarray) -> np.ndarray:
    if image.ndim == 2:
        return image
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def _refine(gray: np.ndarray, corners: np.ndarray, pattern: tuple[int, int]) -> np.ndarray:
    cols, rows = pattern
    grid = corners.reshape(rows, cols, 2)
    # Half the smallest neighbour spacing keeps the window inside one square's corner.
    spacing = min(np.linalg.norm(np.diff(grid, axis=1), axis=2).min(),
                  np.linalg.norm(np.diff(grid, axis=0), axis=2).min())
    half = int(np.clip(spacing * 0.4, 2, 11))
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 60, 1e-4)
    refined = cv2.cornerSubPix(gray, corners.reshape(-1, 1, 2).astype(np.float32),
                               (half, half), (-1, -1), crit)
    return refined.reshape(-1, 2)


def find_corners(image: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Detect the ``pattern`` = (cols, rows) inner corners.

    Returns (cols*rows, 2) float64 pixels in OpenCV's order, or None if the whole board
    is not visible.
    """
    gray = _to_gray(image)
    found, corners = cv2.findChessboardCorners(
        gray, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found or corners is None:
        found, corners = cv2.findChessboardCornersSB(
            gray, pattern,
            flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found or corners is None or len(corners) != pattern[0] * pattern[1]:
            return None
    return _refine(gray, corners, pattern).astype(np.float64)


def align_order(reference: np.ndarray, other: np.ndarray, pattern: tuple[int, int]) -> np.ndarray:
    """Reorder ``other``'s corners so corner k is the same physical corner as in ``reference``.

    A detector may start from either end of the board (a 180-degree turn of the order);
    the two views of a pair see the board from nearly the same side, so the order whose
    first-to-last direction agrees with the reference's is the right one.
    """
    ref_dir = reference[-1] - reference[0]
    if np.dot(ref_dir, other[-1] - other[0]) < 0:
        return other[::-1].copy()
    return other


def draw_corners(image: np.ndarray, corners: np.ndarray | None, pattern: tuple[int, int]) -> np.ndarray:
    """A copy of ``image`` with the detected corners drawn (red cross when none)."""
    out = image.copy() if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if corners is None:
        h, w = out.shape[:2]
        cv2.line(out, (0, 0), (w - 1, h - 1), (0, 0, 255), 2)
        cv2.line(out, (w - 1, 0), (0, h - 1), (0, 0, 255), 2)
        return out
    cv2.drawChessboardCorners(out, pattern, corners.reshape(-1, 1, 2).astype(np.float32), True)
    return out
