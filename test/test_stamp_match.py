"""A frame's inputs matched by stamp across topics, in either order."""

from types import SimpleNamespace

import pytest

from watercraft_msgs_py.stamp_match import StampMatcher


def msg(sec, what=''):
    return SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=0)),
                           what=what)


def test_either_order_completes_a_frame_and_forgets_it():
    m = StampMatcher({'frame': 3, 'horizon': 12})
    assert m.put('horizon', msg(1, 'h1')) == (None, 0)
    inputs, dropped = m.put('frame', msg(1, 'f1'))
    assert (inputs['frame'].what, inputs['horizon'].what, dropped) == ('f1', 'h1', 0)
    assert m.put('frame', msg(2, 'f2')) == (None, 0)
    inputs, _ = m.put('horizon', msg(2, 'h2'))
    assert inputs['frame'].what == 'f2'
    assert not m.stores['frame'] and not m.stores['horizon']


def test_every_kind_is_waited_for():
    m = StampMatcher({'frame': 3, 'horizon': 12, 'mask': 12})
    m.put('frame', msg(5))
    assert m.put('horizon', msg(5)) == (None, 0)
    inputs, _ = m.put('mask', msg(5, 'm5'))
    assert inputs['mask'].what == 'm5'


def test_frames_that_cannot_complete_are_dropped_and_counted():
    m = StampMatcher({'frame': 2, 'horizon': 8})
    assert m.put('frame', msg(1)) == (None, 0)
    assert m.put('frame', msg(2)) == (None, 0)
    assert m.put('frame', msg(3)) == (None, 1)          # beyond the limit: frame 1
    m.put('frame', msg(4))                               # frame 2 dropped likewise
    inputs, dropped = m.put('horizon', msg(4))           # frame 3 is older than 4
    assert inputs is not None and dropped == 1
    assert not m.stores['frame']
    for sec in range(10, 20):                            # horizons alone are not counted
        assert m.put('horizon', msg(sec))[1] == 0
    assert len(m.stores['horizon']) == 8


def test_the_frame_kind_must_be_one_of_the_inputs():
    with pytest.raises(ValueError, match='frame'):
        StampMatcher({'image': 3, 'horizon': 12})
