"""The depth stream's format: what the bridge encodes, a companion reassembles, flags included."""

import numpy as np

from sitl_bridge.camera_stream import FLAG_COLLIDED, HEADER, FrameAssembler, encode_frame


def test_a_frame_round_trips_in_any_datagram_order_with_its_flags():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 20.0, size=(20, 100)).astype(np.float32)
    pose = (1.0, -2.0, -5.0, 0.01, -0.02, 1.5)
    grams = encode_frame(3, 41, 12_345_678, depth, pose, max_datagram=600, flags=FLAG_COLLIDED)
    assert len(grams) > 2 and all(len(g) <= 600 for g in grams)
    rx = FrameAssembler()
    out = [rx.feed(g) for g in grams[::-1]]  # last rows first
    frame = out[-1]
    assert all(f is None for f in out[:-1]) and frame is not None and rx.rejected == 0
    assert (frame.vehicle_id, frame.frame, frame.time_boot_us, frame.collided) == (3, 41, 12_345_678, True)
    np.testing.assert_allclose(frame.pose, pose, rtol=1e-6)
    np.testing.assert_allclose(frame.depth_m, depth, atol=0.0005 + 1e-6)  # millimetres
    calm = FrameAssembler().feed(encode_frame(0, 0, 0, depth[:2], pose)[0])
    assert calm is not None and not calm.collided and calm.flags == 0


def test_malformed_datagrams_are_counted_and_dropped():
    depth = np.full((4, 10), 3.0, dtype=np.float32)
    good = encode_frame(0, 1, 0, depth, (0.0,) * 6)[0]
    rx = FrameAssembler()
    for bad in (good[:10], b"XXXX" + good[4:], good[:HEADER.size] + good[HEADER.size + 2:]):
        assert rx.feed(bad) is None
    assert rx.rejected == 3 and rx.feed(good) is not None
