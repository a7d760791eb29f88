"""The place index that shortlists loop and relocalisation candidates by appearance."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from recorder.sim import World, generate_apartment
from replay.camera import PinholeCamera
from replay.slam import features as feat
from replay.slam.places import PlaceIndex

CAMERA = PinholeCamera.from_hfov(160, 120, 90.0)


@pytest.fixture(scope="module")
def views():
    """ORB features of views every 30° at free places of a generated flat, and of the same
    places seen again 10 cm and 6° off."""
    orb = cv2.ORB.create(nfeatures=500, edgeThreshold=15, patchSize=15, fastThreshold=7)
    spec = generate_apartment(3, 60.0)
    rng = np.random.default_rng(0)
    keyframes, revisits = [], []
    with World(spec, CAMERA) as w:
        x0, y0, _ = spec.start
        places = []
        while len(places) < 6:
            x, y = x0 + rng.uniform(-3, 3), y0 + rng.uniform(-3, 3)
            if w.set_pose(x, y, 0.0):
                places.append((x, y))
        for x, y in places:
            for k in range(12):
                yaw = math.radians(30 * k)
                w.set_pose(x, y, yaw)
                keyframes.append(feat.extract(orb, *w.render(), CAMERA))
                w.set_pose(x + 0.1 * math.cos(yaw + 1.0), y + 0.1 * math.sin(yaw + 1.0), yaw + math.radians(6))
                revisits.append(feat.extract(orb, *w.render(), CAMERA))
    return keyframes, revisits


def test_a_place_seen_again_is_found_as_often_through_the_shortlist_as_by_matching_every_keyframe(views):
    """Candidates by appearance are the 8 keyframes the index votes most for, re-ranked by ORB
    matches (Kp/IndexShortlist): the best of them must show the revisited place (the same spot,
    a view at most 30° round) at least as often as the best of all 72 keyframes matched in full."""
    keyframes, revisits = views
    index = PlaceIndex()
    for kid, f in enumerate(keyframes):
        index.add(kid, f.descriptors)
    everyone = list(range(len(keyframes)))
    bf = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)

    def same_place(k: int, j: int) -> bool:
        return j // 12 == k // 12 and min((j - k) % 12, (k - j) % 12) <= 1

    usable = [k for k, f in enumerate(revisits) if len(f.descriptors) >= 20]
    assert len(usable) >= 30     # a view of a plain wall has almost no features: it tells nothing
    shortlisted = matched = 0
    for k in usable:
        counts = [len(feat.match(bf, revisits[k], f)) for f in keyframes]
        short = index.shortlist(revisits[k].descriptors, everyone, 8)
        shortlisted += same_place(k, min(short, key=lambda j: (-counts[j], j)))
        matched += same_place(k, min(everyone, key=lambda j: (-counts[j], j)))
    assert shortlisted >= matched and shortlisted >= 0.6 * len(usable)


def test_the_shortlist_keeps_to_the_allowed_keyframes_and_is_deterministic(views):
    keyframes, revisits = views
    index = PlaceIndex()
    for kid, f in enumerate(keyframes):
        index.add(kid, f.descriptors)
    q = revisits[5].descriptors
    allowed = [k for k in range(len(keyframes)) if k != 5 and k % 2 == 1]
    short = index.shortlist(q, allowed, 8)
    assert short and set(short) <= set(allowed) and len(short) <= 8
    again = PlaceIndex()
    for kid, f in enumerate(keyframes):
        again.add(kid, f.descriptors)
    assert again.shortlist(q, allowed, 8) == short
    assert np.array_equal(again.scores(q), index.scores(q))


def test_keyframes_come_in_order_and_descriptors_are_orb_sized():
    index = PlaceIndex()
    index.add(0, np.zeros((0, 32), np.uint8))
    index.add(3, np.ones((5, 32), np.uint8))
    assert index.size == 4 and index.scores(np.ones((1, 32), np.uint8))[3] > 0
    with pytest.raises(ValueError, match="after keyframe 3"):
        index.add(2, np.ones((5, 32), np.uint8))
    with pytest.raises(ValueError, match="32"):
        index.add(4, np.ones((5, 16), np.uint8))
