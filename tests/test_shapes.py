"""The pure-Python broadcast of shapes against torch.broadcast_shapes."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from torchpromp._shapes import broadcast_shapes

shape = st.lists(st.sampled_from([0, 1, 2, 3, 5]), max_size=4).map(tuple)


@settings(max_examples=400, deadline=None)
@given(st.lists(shape, max_size=4))
def test_matches_torch_including_errors(shapes):
    try:
        expected = torch.broadcast_shapes(*shapes)
    except RuntimeError:
        with pytest.raises(RuntimeError, match="cannot be broadcast"):
            broadcast_shapes(*shapes)
        return
    out = broadcast_shapes(*shapes)
    assert out == expected and isinstance(out, torch.Size)


def test_torch_sizes_and_no_shapes():
    assert broadcast_shapes() == torch.Size()
    assert broadcast_shapes(torch.Size([4, 1]), torch.Size([3])) == torch.Size([4, 3])
