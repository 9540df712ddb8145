"""Two scanners that wait for each other: the same one gives way every time. When they
took turns (the one that had given way less often gave way), two carts head-on in a
one-cart aisle stepped back and forth for ever: each gave way one command, planned its
tiles again, drove back in, and the fleet's demo hung until its timeout."""
from host.rmmt.fleet_traffic import yielder


def test_of_two_scanners_waiting_for_each_other_the_same_one_always_gives_way():
    chosen, detours = {}, {0: 0, 1: 0}
    first = yielder(chosen, 0, 1, detours, 20)
    assert first == 1                              # the first meeting: the higher id
    for _ in range(6):
        detours[first] += 1                        # it gave way once more
        assert yielder(chosen, 0, 1, detours, 20) == first
        assert yielder(chosen, 1, 0, detours, 20) == first


def test_the_first_meeting_picks_the_one_that_gave_way_less_often():
    assert yielder({}, 2, 5, {2: 1, 5: 3}, 20) == 2
    assert yielder({}, 5, 2, {2: 1, 5: 3}, 20) == 2


def test_each_pair_keeps_its_own_choice():
    chosen, detours = {}, {0: 0, 1: 0, 2: 0}
    assert yielder(chosen, 0, 1, detours, 20) == 1
    detours[1] = 4
    assert yielder(chosen, 1, 2, detours, 20) == 2    # a new pair: chosen afresh
    assert yielder(chosen, 0, 1, detours, 20) == 1    # the old pair keeps its own
    chosen[frozenset((0, 1))] = 0                  # 1 found no way out: 0 gives way now
    assert yielder(chosen, 1, 0, detours, 20) == 0


def test_one_that_has_used_up_its_give_ways_leaves_it_to_the_other():
    chosen, detours = {}, {0: 0, 1: 0}
    assert yielder(chosen, 0, 1, detours, 3) == 1
    detours[1] = 3                                 # its limit: it no longer gives way
    assert yielder(chosen, 0, 1, detours, 3) == 0
    assert yielder(chosen, 1, 0, detours, 3) == 0
