"""Table I lookup: COCO and VOC spellings hit the same entries; the lists are configurable."""
import pytest

from perception.classes import TABLE_I_ALIVE, TABLE_I_DYNAMIC, ClassTable, class_key
from supervisor import config


@pytest.mark.parametrize("name, dynamic, alive", [
    ("person", True, True),
    ("Person", True, True),
    ("motorcycle", True, False),
    ("motorbike", True, False),
    ("airplane", True, False),
    ("aeroplane", True, False),
    ("sports_ball", True, False),
    ("Sports Ball", True, False),
    ("tennis-racket", True, False),
    ("chair", True, False),
    ("dog", True, True),
    ("  giraffe ", True, True),
    ("dining table", False, False),
    ("tv", False, False),
    ("", False, False),
])
def test_default_table(name, dynamic, alive):
    t = ClassTable()
    assert t.is_dynamic(name) is dynamic
    assert t.is_alive(name) is alive


def test_the_configured_classes_default_to_table_i():
    # Table I of both papers: 26 dynamic classes, 11 of them alive
    cfg = config.Config().classes
    assert cfg.dynamic == list(TABLE_I_DYNAMIC) and len(TABLE_I_DYNAMIC) == 26
    assert cfg.alive == list(TABLE_I_ALIVE) and len(TABLE_I_ALIVE) == 11
    t = ClassTable(cfg.dynamic, cfg.alive)
    assert all(t.is_dynamic(n) for n in TABLE_I_DYNAMIC)
    assert all(t.is_alive(n) for n in TABLE_I_ALIVE)


def test_configured_coco_spelling_matches_voc_name():
    t = ClassTable(dynamic=["motorcycle", "Forklift"], alive=[])
    assert t.is_dynamic("motorbike") and t.is_dynamic("motorcycle")
    assert t.is_dynamic("forklift")
    assert not t.is_dynamic("person")
    assert not t.is_alive("person")


def test_extra_aliases_and_same_class():
    t = ClassTable(extra_aliases={"pedestrian": "person"})
    assert t.is_alive("Pedestrian")
    assert t.same_class("motorcycle", "Motorbike")
    assert not t.same_class("car", "truck")
    assert class_key("Sports_Ball") == "sportsball"


def test_bad_lists_are_rejected():
    with pytest.raises(TypeError):
        ClassTable(dynamic="person")
    with pytest.raises(ValueError):
        ClassTable(dynamic=["person", " "])
    with pytest.raises(TypeError):
        ClassTable().is_dynamic(None)
