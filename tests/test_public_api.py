"""The public namespace: one `from ... import X as X` line per name, all listed in __all__."""

import re
from pathlib import Path

import wrapjax

INIT = Path(wrapjax.__file__).read_text()


def test_every_reexport_is_in_all_and_resolves():
    exported = set(re.findall(r"^from \S+ import (\w+) as \1$", INIT, re.M))
    assert exported, "no re-exports found"
    assert exported <= set(wrapjax.__all__), sorted(exported - set(wrapjax.__all__))
    for name in wrapjax.__all__:
        assert getattr(wrapjax, name) is not None, name


def test_all_has_no_duplicates_and_no_private_names():
    assert len(wrapjax.__all__) == len(set(wrapjax.__all__))
    assert not [n for n in wrapjax.__all__ if n.startswith("_")]
