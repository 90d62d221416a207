"""
The direct numpy kernels give numpy's answers bit for bit (the frame's outputs must not move).

``ellipsoid_perception.numpy_direct`` calls the C kernels behind ``np.einsum`` and
``np.linalg.eigh`` without their Python wrappers, for the registration and the Khachiyan loop;
these pin them to the functions they replace on the shapes those pass, strided outputs
included, and a non-finite matrix's answer (numpy's NaN) is numpy's too.
"""
from ellipsoid_perception.numpy_direct import einsum, symmetric_eigh
import numpy as np
import pytest


@pytest.mark.parametrize('subscripts, shapes', [
    ('ij,ij->i', [(17, 2), (17, 2)]),
    ('cn,cn->c', [(4, 9), (4, 9)]),
    ('cn,cn,cn->c', [(3, 40), (3, 40), (3, 40)]),
    ('cij,cj->ci', [(5, 3, 3), (5, 3)]),
    ('cni,ci->cn', [(5, 8, 3), (5, 3)]),
    ('ni,nj->ij', [(33, 2), (33, 2)]),
])
def test_einsum_is_numpys_bitwise(subscripts: str, shapes: list) -> None:
    rng = np.random.default_rng(len(subscripts))
    operands = [rng.normal(size=shape) for shape in shapes]
    want = np.einsum(subscripts, *operands)
    got = einsum(subscripts, *operands)
    assert got.shape == want.shape and np.array_equal(got, want)


def test_einsum_into_a_strided_column_is_numpys_bitwise() -> None:
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=(50, 2)), rng.normal(size=(50, 2))
    rows = np.zeros((50, 9))
    einsum('ij,ij->i', a, b, out=rows[:, 3])
    assert np.array_equal(rows[:, 3], np.einsum('ij,ij->i', a, b))
    assert not rows[:, :3].any() and not rows[:, 4:].any()


@pytest.mark.parametrize('size', [2, 3])
def test_eigh_is_numpys_bitwise(size: int) -> None:
    rng = np.random.default_rng(size)
    for _ in range(200):
        half = rng.normal(size=(size, size)) * 10.0 ** rng.uniform(-4.0, 4.0)
        matrix = half @ half.T
        values, vectors = symmetric_eigh(matrix)
        want_values, want_vectors = np.linalg.eigh(matrix)
        assert np.array_equal(values, want_values) and np.array_equal(vectors, want_vectors)
    stack = rng.normal(size=(6, 3, 3))
    stack = stack @ np.swapaxes(stack, 1, 2)
    assert all(np.array_equal(g, w) for g, w in zip(symmetric_eigh(stack),
                                                    np.linalg.eigh(stack)))


@pytest.mark.parametrize('bad', [np.nan, np.inf])
def test_eigh_of_a_non_finite_matrix_answers_as_numpy_does(bad: float) -> None:
    matrix = np.array([[1.0, bad], [bad, 1.0]])
    values, vectors = symmetric_eigh(matrix)
    assert np.isnan(values).all()                      # what numpy gives: no exception
    for got, want in zip((values, vectors), np.linalg.eigh(matrix)):
        np.testing.assert_array_equal(got, want)      # NaN where numpy has NaN
