"""The second look at small boxes (models.grounding.zoom): the window, the crop and the way back."""

import numpy as np
import pytest

from dearllava.errors import ConfigError
from dearllava.models.grounding.answer import Box, iou
from dearllava.models.grounding.zoom import NO_ZOOM, ZoomConfig, box_from_window, crop_view, zoom_window


def test_window_is_context_times_the_box_centred_and_square_in_view_fractions():
    box = Box(0.40, 0.40, 0.45, 0.52)  # 5% wide, 12% tall
    w = zoom_window(box, ZoomConfig(context=2.5, min_window=0.1))
    assert w is not None
    assert w.x2 - w.x1 == pytest.approx(0.30) and w.y2 - w.y1 == pytest.approx(0.30)
    assert 0.5 * (w.x1 + w.x2) == pytest.approx(0.425) and 0.5 * (w.y1 + w.y2) == pytest.approx(0.46)


def test_window_is_shifted_inside_the_view_not_shrunk():
    w = zoom_window(Box(0.95, 0.0, 0.99, 0.05), ZoomConfig(context=2.5, min_window=0.3))
    assert (w.x1, w.x2) == pytest.approx((0.70, 1.0)) and (w.y1, w.y2) == pytest.approx((0.0, 0.3))


def test_no_second_look_for_a_large_box_or_when_disabled():
    assert zoom_window(Box(0.2, 0.2, 0.6, 0.7), ZoomConfig(min_zoom=1.5)) is None  # crop would be the whole view
    assert zoom_window(Box(0.40, 0.40, 0.45, 0.52), NO_ZOOM) is None
    small = zoom_window(Box(0.50, 0.50, 0.51, 0.51), ZoomConfig(min_window=0.25))
    assert small.x2 - small.x1 == pytest.approx(0.25)  # at most 4x


@pytest.mark.parametrize("kwargs", [{"context": 0.5}, {"min_window": 0.0}, {"min_window": 1.5}, {"min_zoom": 0.9},
                                    {"on_lost": "guess"}])
def test_bad_settings_are_clear_errors(kwargs):
    with pytest.raises(ConfigError):
        ZoomConfig(**kwargs)


def test_crop_enlarges_the_window_and_the_box_maps_back():
    h, w = 180, 320
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[80:100, 150:166] = (255, 0, 0)  # a 16 x 20 px red target
    target = Box.from_pixels(150, 80, 166, 100, w, h)
    win = zoom_window(target, ZoomConfig(context=3.0, min_window=0.1))
    zoomed = crop_view(rgb, win)
    assert zoomed.shape == rgb.shape and zoomed.dtype == np.uint8
    red = (zoomed[..., 0] > 128) & (zoomed[..., 1] < 64)
    rows, cols = np.nonzero(red)
    seen = Box.from_pixels(cols.min(), rows.min(), cols.max() + 1, rows.max() + 1, w, h)
    assert red.sum() > 10 * 16 * 20 * 0.8  # about (1 / 0.3)^2 = 11x the pixels
    back = box_from_window(seen, win)
    assert iou(back, target) > 0.9
