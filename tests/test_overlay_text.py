"""The overlay's text: crisp, on a solid box, nothing drawn beside it."""

from __future__ import annotations

import numpy as np
import pytest

from imageglove.camera import default_camera
from imageglove.glove import default_glove
from imageglove.overlay import _text, annotate
from imageglove.pipeline import Tracker


@pytest.mark.parametrize(("scale", "color"), [(0.5, (255, 255, 255)), (0.42, (40, 40, 220))])
def test_text_is_drawn_on_a_solid_box_and_nowhere_else(scale, color, rng) -> None:
    background = rng.integers(60, 200, (60, 300, 3), dtype=np.uint8)
    img = background.copy()
    _text(img, "palm: measured 0.88", (8, 30), scale, color)
    rows, cols = np.nonzero(np.any(img != background, axis=2))
    box = img[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1].astype(float)
    # Every pixel of the drawn rectangle is the text's colour blended over black: none of
    # the background shows through, and no dark copy of the text drifts beside it.
    c = np.asarray(color, float)
    t = np.clip(box @ c / (c @ c), 0.0, 1.0)
    np.testing.assert_allclose(box, t[..., None] * c, rtol=0, atol=2.0)  # grey levels
    assert np.mean(t == 0.0) > 0.5  # mostly box
    ink = np.nonzero(t > 0.5)
    assert ink[0].size > 50  # and legible text, inside the box's margin
    assert ink[0].min() > 0 and ink[1].min() > 0
    assert ink[0].max() < box.shape[0] - 1 and ink[1].max() < box.shape[1] - 1


def test_annotate_draws_every_status_line() -> None:
    camera, glove = default_camera(), default_glove()
    frame = np.full((camera.height, camera.width, 3), 128, np.uint8)
    pose = Tracker(camera, glove).process(frame, 0.0)  # nothing in view: all lost
    out = annotate(frame, pose, camera, glove, label="fist")
    assert np.array_equal(out[200:], frame[200:])  # text only, top left
    rows = np.nonzero(np.any(out != frame, axis=(1, 2)))[0]
    # one dark panel of six lines (the palm's and five digits', 16 px apart): no gaps
    # for the background to show between them
    assert np.array_equal(rows, np.arange(rows.min(), rows.max() + 1))
    assert rows.min() < 10 and rows.max() > 18 + 5 * 16
