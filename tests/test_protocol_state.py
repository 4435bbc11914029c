"""Session state machine and request -> reply table of the protocol.

Truth: the issue's state machine written out as walks a robot program makes, and the
rule that every request not listed is OUT_OF_ORDER (docs/protocol.md's table is checked
against the code in test_protocol_doc.py).
"""

from __future__ import annotations

import pytest

from pathcorr.errors import ProtocolError
from pathcorr.interface import messages as m
from pathcorr.interface.errors import ErrorCode

S, T = m.SessionState, m.MsgType


def walk(start, requests):
    state = start
    for r in requests:
        state = m.next_state(state, r)
    return state


def test_training_and_measurement_walks():
    training = [T.HELLO, T.SELECT, T.TRAIN_BEGIN, T.MEASURE_AT, T.MEASURE_AT, T.TRAIN_END]
    assert walk(S.IDLE, training) == S.READY
    assert walk(S.IDLE, training[:3]) == S.TRAINING
    run = [T.RUN_BEGIN, T.MEASURE_POINT, T.MEASURE_POINT, T.RUN_END, T.CORRECTIONS_REQUEST]
    assert walk(S.READY, run[:3]) == S.MEASURING
    assert walk(S.READY, run) == S.READY


@pytest.mark.parametrize("state", list(S))
def test_hello_and_status_are_legal_everywhere(state):
    assert m.next_state(state, T.HELLO) == S.READY
    assert m.next_state(state, T.STATUS_REQUEST) == state


def test_abort_leaves_any_open_step():
    for state in (S.READY, S.TRAINING, S.MEASURING):
        assert m.next_state(state, T.ABORT) == S.READY


@pytest.mark.parametrize("state, msg_type", [
    (S.IDLE, T.SELECT), (S.IDLE, T.ABORT), (S.IDLE, T.CORRECTIONS_REQUEST),
    (S.READY, T.MEASURE_POINT), (S.READY, T.MEASURE_AT), (S.READY, T.RUN_END),
    (S.TRAINING, T.RUN_BEGIN), (S.TRAINING, T.TRAIN_BEGIN), (S.TRAINING, T.CORRECTIONS_REQUEST),
    (S.MEASURING, T.TRAIN_BEGIN), (S.MEASURING, T.SELECT), (S.MEASURING, T.RUN_BEGIN),
    (S.READY, T.ACK), (S.READY, T.ERROR), (S.READY, 0x55),
])
def test_out_of_order_names_the_legal_requests(state, msg_type):
    with pytest.raises(ProtocolError) as info:
        m.next_state(state, msg_type)
    assert info.value.code == ErrorCode.OUT_OF_ORDER
    text = str(info.value)
    assert state.name in text and "STATUS_REQUEST" in text and "HELLO" in text


def test_corrections_only_in_ready_and_measure_point_only_in_measuring():
    assert [s for s in S if T.CORRECTIONS_REQUEST in m.LEGAL_IN_STATE[s]] == [S.READY]
    assert [s for s in S if T.MEASURE_POINT in m.LEGAL_IN_STATE[s]] == [S.MEASURING]
    assert [s for s in S if T.MEASURE_AT in m.LEGAL_IN_STATE[s]] == [S.TRAINING]
    assert m.LEGAL_IN_STATE[S.IDLE] == {T.HELLO, T.STATUS_REQUEST}


def test_every_request_has_one_reply_of_the_documented_form():
    requests = {t for t in T if t < 0x80}
    assert set(m.REPLY_TO) == requests
    for req, rep in m.REPLY_TO.items():
        assert rep in (T.ACK, req + 0x80)
    data_replies = {t for t in T if t >= 0x80} - {T.ACK, T.ERROR}
    assert data_replies == set(m.REPLY_TO.values()) - {T.ACK}
    assert {t for (_, t) in m.TRANSITIONS} == requests
