"""Connected-component statistics and grouped edge boxes, against OpenCV's own."""

import cv2
import numpy as np
import pytest

from watercraft_vision.core.components import boxes_from_mask
from watercraft_vision.core.components import component_boxes
from watercraft_vision.core.components import component_labels
from watercraft_vision.core.components import component_stats
from watercraft_vision.core.components import foreground_pixels


@pytest.mark.parametrize('connectivity', [4, 8])
@pytest.mark.parametrize('density', [0.02, 0.3])
def test_stats_match_opencv(connectivity, density):
    rng = np.random.default_rng(int(density * 100) + connectivity)
    mask = (rng.random((60, 80)) < density).astype(np.uint8)
    count, labels, stats = component_stats(mask, connectivity)
    ref_count, ref_labels, ref_stats, _ = cv2.connectedComponentsWithStats(
        mask, connectivity=connectivity)
    assert count == ref_count > 2
    np.testing.assert_array_equal(labels, ref_labels)
    np.testing.assert_array_equal(stats, ref_stats)


def test_stats_of_an_empty_mask_are_the_background():
    count, labels, stats = component_stats(np.zeros((5, 6), np.uint8))
    assert count == 1 and not labels.any()
    assert list(stats[0]) == [0, 0, 6, 5, 30]


def test_boxes_group_close_pixels_and_shrink_to_them():
    mask = np.zeros((40, 60), np.uint8)
    mask[10, 10] = mask[10, 13] = mask[12, 11] = 255     # one group at merge_px 2
    mask[30, 50] = 255                                   # a speck alone
    assert boxes_from_mask(mask, merge_px=2, min_area_px=2) == [(10, 10, 4, 3, 3)]
    assert boxes_from_mask(mask, merge_px=0, min_area_px=1) == [
        (10, 10, 1, 1, 1), (11, 12, 1, 1, 1), (13, 10, 1, 1, 1), (50, 30, 1, 1, 1)]
    with pytest.raises(ValueError):
        boxes_from_mask(np.zeros((4, 4, 3), np.uint8))


@pytest.mark.parametrize('connectivity', [4, 8])
def test_stats_match_opencv_when_the_foreground_starts_anywhere(connectivity):
    # Only the foreground's box is labelled; starting it on an odd row or column would
    # number the components differently from OpenCV on the whole image.
    rng = np.random.default_rng(connectivity)
    for top, left in ((0, 0), (1, 0), (0, 1), (7, 13), (30, 41)):
        mask = np.zeros((64, 90), np.uint8)
        mask[top:top + 25, left:left + 40] = rng.random((25, 40)) < 0.25
        count, labels, stats = component_stats(mask, connectivity)
        ref_count, ref_labels, ref_stats, _ = cv2.connectedComponentsWithStats(
            mask, connectivity=connectivity)
        assert count == ref_count > 5
        np.testing.assert_array_equal(labels, ref_labels)
        np.testing.assert_array_equal(stats[1:], ref_stats[1:])


@pytest.mark.parametrize('connectivity', [4, 8])
@pytest.mark.parametrize('density', [0.0, 0.02, 0.3, 0.6])
def test_labels_alone_are_those_of_the_stats(connectivity, density):
    rng = np.random.default_rng(int(density * 100) + connectivity)
    mask = np.zeros((90, 120), np.uint8)
    mask[7:83, 5:111] = rng.random((76, 106)) < density
    count, labels = component_labels(mask, connectivity)
    ref_count, ref_labels, _ = component_stats(mask, connectivity)
    assert count == ref_count
    assert labels.dtype == ref_labels.dtype
    np.testing.assert_array_equal(labels, ref_labels)


@pytest.mark.parametrize('density', [0.02, 0.3])
def test_boxes_of_chosen_components_are_their_stats(density):
    rng = np.random.default_rng(int(density * 100))
    mask = (rng.random((70, 90)) < density).astype(np.uint8)
    count, labels, stats = component_stats(mask)
    pixels, owner = foreground_pixels(mask, labels)
    np.testing.assert_array_equal(np.bincount(owner, minlength=count)[1:], stats[1:, 4])
    wanted = np.arange(count - 1, 0, -3)
    np.testing.assert_array_equal(component_boxes(pixels, owner, wanted, count, 90),
                                  stats[wanted])
    assert component_boxes(pixels, owner, [], count, 90).shape == (0, 5)
