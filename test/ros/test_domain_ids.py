"""node_helpers.domain_id: every ROS test's domain comes from one helper that honours ROS_DOMAIN_ID."""
import itertools
import re
from pathlib import Path

import pytest

from node_helpers import BLOCKS, FIRST_SLOT, SLOTS, domain_id, suite_block

SLOT_RANGE = range(FIRST_SLOT, FIRST_SLOT + SLOTS)


def test_unset_keeps_the_historical_ids_away_from_domain_zero():
    assert [domain_id(s, "") for s in SLOT_RANGE] == list(range(40, 72))
    assert [domain_id(s, "0") for s in SLOT_RANGE] == list(range(40, 72))


def test_copies_with_different_ros_domain_id_never_share_a_domain():
    ids = {b: {domain_id(s, str(b)) for s in SLOT_RANGE} for b in range(BLOCKS)}
    for a, b in itertools.combinations(ids, 2):
        assert not ids[a] & ids[b], (a, b, sorted(ids[a] & ids[b]))
    every = set().union(*ids.values())
    assert len(every) == BLOCKS * SLOTS and min(every) >= 1 and max(every) <= 232
    # the block follows ROS_DOMAIN_ID modulo BLOCKS
    assert domain_id(41, "9") == domain_id(41, str(9 % BLOCKS)) != domain_id(41, "1" if 9 % BLOCKS != 1 else "3")


def test_bad_slot_and_bad_variable_are_named():
    with pytest.raises(ValueError, match=r"domain slot 39: must be in 40\.\.71"):
        domain_id(39)
    with pytest.raises(ValueError, match=r"domain slot 72: must be in 40\.\.71"):
        domain_id(72)
    with pytest.raises(ValueError, match=r"ROS_DOMAIN_ID: 'abc' is not an integer"):
        suite_block("abc")
    with pytest.raises(ValueError, match=r"ROS_DOMAIN_ID: must be >= 0, got -2"):
        suite_block("-2")


def test_no_ros_test_hard_codes_a_domain_id():
    """Literal ids bypass the helper: two copies of the suite would then share them."""
    here = Path(__file__).parent
    bad = []
    pats = [r"ROS_DOMAIN_ID\"?\s*[,=]\s*\"\d+\"", r"domain_id\s*=\s*\d+", r"--domain-id\",\s*\"\d+\""]
    for f in sorted(here.glob("*.py")):
        for n, line in enumerate(f.read_text().splitlines(), 1):
            if any(re.search(p, line) for p in pats):
                bad.append(f"{f.name}:{n}: {line.strip()}")
    assert not bad, bad
