"""workflows.chunk_execution: a prefix of each chunk, or a temporally ensembled chunk every step."""

from __future__ import annotations

import numpy as np
import pytest

from robots.errors import ConfigError
from workflows.chunk_execution import ChunkExecution, parse_execution


def test_the_first_execute_steps_actions_of_each_chunk_are_sent_in_order():
    ex = ChunkExecution(execute_steps=3)
    chunk = np.arange(10.0)[:, None] * np.ones((1, 2))  # (10, 2)
    assert ex.needs_chunk
    ex.add(chunk)
    sent = []
    while not ex.needs_chunk:
        sent.append(ex.pop())
    np.testing.assert_array_equal(sent, chunk[:3])


def test_with_an_ensemble_every_step_asks_for_a_chunk_and_sends_the_ensembled_action():
    ex = ChunkExecution(execute_steps=1, ensemble=0.0)  # equal weights: the mean
    ex.add(np.array([[0.0], [10.0]]))
    np.testing.assert_array_equal(ex.pop(), [0.0])
    assert ex.needs_chunk
    ex.add(np.array([[20.0], [30.0]]))
    np.testing.assert_allclose(ex.pop(), [15.0])  # step 1: (10 + 20) / 2
    ex.reset()
    ex.add(np.array([[5.0]]))
    np.testing.assert_array_equal(ex.pop(), [5.0])  # a new episode forgets the running chunks


def test_an_ensemble_with_more_than_one_step_per_chunk_is_refused():
    with pytest.raises(ConfigError, match="execute_steps must be 1"):
        ChunkExecution(execute_steps=8, ensemble=0.01)
    with pytest.raises(ConfigError, match="execute_steps must be >= 1"):
        ChunkExecution(execute_steps=0)


def test_executions_are_parsed_from_their_command_line_spelling():
    assert parse_execution("8") == (8, None)
    assert parse_execution("ens0.01") == (1, 0.01)
    assert parse_execution("ens-0.1") == (1, -0.1)  # the newest chunk favoured
    for bad in ("0", "x", "ensnan", "ens"):
        with pytest.raises(ConfigError, match=f"execution {bad!r}"):
            parse_execution(bad)
