"""steering.carray.address: the same address as ndarray.ctypes.data for every array."""
import numpy as np
import pytest

from kinorrt.steering.carray import address


@pytest.mark.parametrize("a", [
    np.zeros((5, 4)), np.arange(7, dtype=np.int64), np.zeros(0), np.zeros((0, 3)),
    np.zeros((6, 4))[2:], np.zeros((6, 4))[:, 1:], np.broadcast_to(np.ones(3), (4, 3)),
    np.frombuffer(b"\0" * 16), np.zeros(3, dtype=np.uint8), np.zeros((3, 3)).T])
def test_address_is_ctypes_data(a):
    assert address(a) == a.ctypes.data
