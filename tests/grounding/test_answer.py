import math

import pytest

from dearllava.models.grounding.answer import NOT_FOUND, Box, format_answer, iou, parse_answer


def test_format_then_parse_roundtrip():
    box = Box(0.123, 0.3, 0.456, 0.88)
    text = format_answer(box)
    assert text == "[0.12, 0.30, 0.46, 0.88]"
    ans = parse_answer(text)
    assert ans.status == "found" and ans.found
    assert ans.box.as_list() == pytest.approx([0.12, 0.30, 0.46, 0.88])


def test_format_clips_to_single_number_tokens():
    assert format_answer(Box(0.0, 0.0, 1.0, 1.0)) == "[0.00, 0.00, 0.99, 0.99]"
    assert format_answer(None) == NOT_FOUND


def test_parse_tolerates_surrounding_text_and_spacing():
    ans = parse_answer("  the box is [0.1,0.2 ,  0.5,0.6] </s> trailing")
    assert ans.status == "found"
    assert ans.box.as_list() == pytest.approx([0.1, 0.2, 0.5, 0.6])


def test_parse_swapped_corners_are_reordered():
    ans = parse_answer("[0.50, 0.60, 0.10, 0.20]")
    assert ans.status == "found"
    assert ans.box.as_list() == pytest.approx([0.1, 0.2, 0.5, 0.6])


def test_parse_out_of_range_is_malformed_not_clipped_silently():
    ans = parse_answer("[0.10, 0.20, 1.70, 0.60]")
    assert ans.status == "malformed" and ans.box is None
    assert "outside" in ans.reason
    # within rounding tolerance: clipped
    ans = parse_answer("[-0.01, 0.20, 1.01, 0.60]")
    assert ans.status == "found" and ans.box.x1 == 0.0 and ans.box.x2 == 1.0


@pytest.mark.parametrize("text", ["not found", "Not Found.", "target not   found"])
def test_parse_not_found(text):
    ans = parse_answer(text)
    assert ans.status == "not_found" and ans.box is None and ans.raw == text


@pytest.mark.parametrize(
    "text",
    ["", "[0.1, 0.2, 0.3]", "[a, b, c, d]", "0.1 0.2 0.3 0.4", "[0.30, 0.30, 0.30, 0.80]", "🤖" * 5, "[0.1, 0.2, 0.3, 0.4"],
)
def test_parse_malformed_never_raises_and_keeps_raw(text):
    ans = parse_answer(text)
    assert ans.status == "malformed" and ans.box is None and ans.raw == text and ans.reason


def test_parse_non_string_input():
    ans = parse_answer(None)
    assert ans.status == "malformed" and ans.raw == "None"


def test_iou_values():
    a = Box(0.0, 0.0, 0.5, 0.5)
    assert iou(a, a) == pytest.approx(1.0)
    assert iou(a, Box(0.25, 0.0, 0.75, 0.5)) == pytest.approx(1 / 3)
    assert iou(a, Box(0.6, 0.6, 0.9, 0.9)) == 0.0


def test_box_rejects_swapped_and_nan():
    with pytest.raises(ValueError):
        Box(0.5, 0.0, 0.1, 1.0)
    with pytest.raises(ValueError):
        Box(math.nan, 0.0, 0.1, 1.0)


def test_centroid_pixel_convention():
    # a box covering exactly pixel column 10 and row 4 of a 20x8 image has its centroid at (10, 4)
    b = Box.from_pixels(10, 4, 11, 5, 20, 8)
    assert b.centroid_pixels(20, 8) == pytest.approx((10.0, 4.0))
