import numpy as np

from tubemesh.mesher.transfinite import eval_curve, eval_patch, hex_tfi, quad_tfi, tfi_fill


def _grid(f, *params):
    P = np.meshgrid(*params, indexing="ij")
    return f(*P)


def test_quad_tfi_reproduces_coons_patch_of_polynomial_edges():
    # x(u, v) = bilinear blend is exact for maps that are "linear in u or v" sums, e.g. a ruled
    # combination  X = A(u) (1 - v) + B(u) v + C(v) (1 - u) + D(v) u - bilinear corners.
    u = np.linspace(0, 1, 7)
    v = np.linspace(0, 1, 5)

    def f(U, Vv):
        return np.stack([U + 0.3 * np.sin(2 * U) * (1 - Vv), Vv + 0.2 * Vv * U ** 3, 0.1 * np.cos(Vv) * U], -1)
    X = _grid(f, u, v)
    Y = quad_tfi(X[:, 0], X[:, -1], X[0], X[-1], u, v)
    np.testing.assert_allclose(Y, X, atol=1e-14)


def test_tfi_boundary_exact_and_planar_boundary_stays_planar():
    rng = np.random.default_rng(1)
    Nu, Nv = 6, 9
    X = np.zeros((Nu, Nv, 3))
    t = np.linspace(0, np.pi / 2, Nu)
    s = np.linspace(0, 1, Nv)
    X[:, 0, :2] = np.c_[np.cos(t), np.sin(t)]
    X[:, -1, :2] = 2 * np.c_[np.cos(t), np.sin(t)]
    X[0, :, :2] = np.c_[1 + s, 0 * s]
    X[-1, :, :2] = np.c_[0 * s, 1 + s]
    X[1:-1, 1:-1] = rng.normal(size=(Nu - 2, Nv - 2, 3))      # ignored
    au = np.sort(rng.uniform(size=Nu)); au[0], au[-1] = 0, 1
    Y = tfi_fill(X, [au, np.linspace(0, 1, Nv)])
    np.testing.assert_array_equal(Y[0], X[0])
    np.testing.assert_array_equal(Y[:, -1], X[:, -1])
    assert np.abs(Y[..., 2]).max() == 0.0


def test_hex_tfi_exact_for_trilinear_and_batched():
    a = [np.linspace(0, 1, n) for n in (4, 5, 6)]

    def f(U, V, W):
        return np.stack([U + 0.2 * V * W, V - 0.1 * U * V * W, W + 0.3 * U * V], -1)
    X = _grid(f, *a)
    B = np.stack([X, 2 * X + 1])
    Y = hex_tfi(B)
    np.testing.assert_allclose(Y[0], X, atol=1e-14)
    np.testing.assert_allclose(Y[1], 2 * X + 1, atol=1e-14)


def test_hex_tfi_reproduces_separable_face_data_with_graded_alpha():
    # function = g(U) + h(V) + k(W) is reproduced by the Boolean sum for any blending alpha
    # as long as alpha matches the node parameters
    g = np.array([0, .05, .2, .5, 1.0])
    a = [g, np.linspace(0, 1, 4), np.linspace(0, 1, 3) ** 2]

    def f(U, V, W):
        return np.stack([np.sin(U), V ** 3 + U, np.exp(W) + V], -1)
    X = _grid(f, *a)
    Y = hex_tfi(X, a)
    np.testing.assert_allclose(Y, X, atol=1e-14)


def test_eval_curve_and_patch_interpolate_nodes():
    rng = np.random.default_rng(0)
    G = 4
    C = rng.normal(size=(3, G + 1, 3))
    t = np.linspace(0, 1, G + 1)
    np.testing.assert_allclose(eval_curve(C, t), C, atol=1e-13)
    np.testing.assert_allclose(eval_curve(C, np.tile(t, (3, 1))), C, atol=1e-13)
    Pn = rng.normal(size=(2, G + 1, G + 1, 3))
    np.testing.assert_allclose(eval_patch(Pn, t, t), Pn, atol=1e-13)
    # a quadratic patch is reproduced at arbitrary parameters
    u = np.array([0.1, 0.77])
    T = np.linspace(0, 1, G + 1)
    Q = np.stack(np.meshgrid(T, T, indexing="ij"), -1)
    Q = np.concatenate([Q, (Q[..., :1] ** 2 - Q[..., 1:] * Q[..., :1])], -1)[None]
    out = eval_patch(Q, u, u)[0]
    U, V = np.meshgrid(u, u, indexing="ij")
    np.testing.assert_allclose(out[..., 2], U ** 2 - V * U, atol=1e-13)
