"""Labels from a bag bounded where they become file names (slug: <= 100 characters + hash) and log lines
(clip: <= 200 characters, saying it was cut); walker_daq/bags/labels.py."""

from walker_analysis.postprocess.batch import safe_name
from walker_daq.bags.labels import clip, slug
from walker_daq.bags.recording import default_output


def test_short_labels_keep_their_names():
    assert slug("L#4") == "L4" and safe_name("L#4") == "L4" and slug("///") == "trial"
    assert default_output("L#4").startswith("walker_L4_")


def test_long_labels_are_cut_with_a_hash_that_keeps_them_apart():
    a, b = "x" * 300 + "a", "x" * 300 + "b"
    assert len(slug(a)) == 100 + 9 and slug(a)[:100] == "x" * 100
    assert slug(a) != slug(b)
    huge = "L" * 1_000_000
    assert len(safe_name(huge)) <= 109 and len(default_output(huge)) < 140


def test_clip_says_it_cut():
    assert clip("L#4") == "L#4"
    text = clip("y" * 1_000_000)
    assert len(text) < 260 and text.startswith("y" * 200) and "cut: 1000000 characters" in text
