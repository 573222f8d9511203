"""The force-balance columns of ``/coupling/windows`` (coupler/schemes/records.py): x, y in 2D as they
were, and in 3D the z component with a plate's nodal loads ``(F_w, M_x, M_y)`` (with its membrane
``(F_w, M_x, M_y, F_1, F_2)``) turned into a force."""
import numpy as np

from coupler.schemes.records import WindowRecord


def record():
    return WindowRecord(0, 0.01, 10, 1, 1, 0.0, 0.0, 0.0, 0, 0.0)


def test_2d_record_keeps_its_fields_and_values():
    r = record()
    loads = {"beam": np.array([[1.0, 2.0, 5.0], [3.0, -1.0, 7.0]])}
    r.set_forces({"beam": {"force_fluid": np.array([4.0, 1.0]), "force_face": np.array([3.5, 0.5])}}, loads)
    assert (r.force_structure_x, r.force_structure_y) == (4.0, 1.0)
    assert (r.force_fluid_x, r.force_face_y) == (4.0, 0.5)
    assert set(vars(r)) == set(WindowRecord.FIELDS)  # no z attributes: 2D checkpoints hold what they held
    assert WindowRecord.fields(2) == WindowRecord.FIELDS


def test_3d_plate_loads_are_a_force_along_the_normal():
    n = np.array([0.0, -0.6, 0.8])
    F = np.array([[2.0, 10.0, -3.0], [1.5, 4.0, 8.0], [0.5, -2.0, 1.0]])  # (F_w, M_x, M_y): moments ignored
    r = record()
    r.set_forces({"plate": {"force_fluid": np.array([0.1, -2.4, 3.3]), "force_face": np.array([0.0, -2.0, 2.9])}},
                 {"plate": F}, {"plate": n})
    np.testing.assert_allclose([r.force_structure_x, r.force_structure_y, r.force_structure_z], 4.0 * n, rtol=1e-15)
    assert (r.force_fluid_x, r.force_fluid_y, r.force_fluid_z) == (0.1, -2.4, 3.3)
    assert r.force_face_z == 2.9
    # with the membrane's in-plane nodal forces, given the plate's axes (rows e1, e2, n)
    e1 = np.array([1.0, 0.0, 0.0])
    axes = np.array([e1, np.cross(n, e1), n])
    F5 = np.column_stack([F, [1.0, -2.0, 0.5], [0.25, 0.25, 0.5]])
    r.set_forces({"plate": {"force_fluid": np.zeros(3), "force_face": np.zeros(3)}}, {"plate": F5}, {"plate": axes})
    np.testing.assert_allclose([r.force_structure_x, r.force_structure_y, r.force_structure_z],
                               4.0 * n - 0.5 * axes[0] + 1.0 * axes[1], rtol=1e-15, atol=1e-15)
    cols = WindowRecord.fields(3)
    assert cols[:12] == WindowRecord.FIELDS[:12] and set(cols) == set(WindowRecord.FIELDS) | set(WindowRecord.FIELDS_Z)
    assert cols[12:15] == ("force_fluid_x", "force_fluid_y", "force_fluid_z")


def test_3d_columns_are_written(tmp_path):
    """A 3D coupled run writes the z columns (and a 2D one does not: tests/app/test_builtin_scenes.py)."""
    import h5py

    from mpsfem.scene import load_scene
    from coupler.runs.coupled import run_coupled

    res = run_coupled(load_scene("dam_break_plate_3d", ["scene.t_end=0.3"]), tmp_path, quiet=True)
    assert res.status == "completed", res.message
    with h5py.File(tmp_path / "results.h5") as f:
        g = f["coupling/windows"]
        assert set(WindowRecord.fields(3)) <= set(g)
        fs = np.stack([g[f"force_structure_{c}"][()] for c in "xyz"], axis=1)
        ff = np.stack([g[f"force_fluid_{c}"][()] for c in "xyz"], axis=1)
        load = g["load"][()]
    assert np.abs(ff[:, 0]).max() > 10.0
    # the plate's membrane (the default) carries the in-plane part too: every component balances
    np.testing.assert_allclose(fs, ff, rtol=1e-9, atol=1e-9 * np.abs(ff).max())
    assert np.all(np.isfinite(ff))
    # load = sum F_w along n = -x; without the membrane the structure gets the normal force only
    res = run_coupled(load_scene("dam_break_plate_3d", ["scene.t_end=0.1", "structures.0.membrane=false"]),
                      tmp_path / "bending", quiet=True)
    assert res.status == "completed", res.message
    with h5py.File(tmp_path / "bending" / "results.h5") as f:
        g = f["coupling/windows"]
        fs = np.stack([g[f"force_structure_{c}"][()] for c in "xyz"], axis=1)
        ff = np.stack([g[f"force_fluid_{c}"][()] for c in "xyz"], axis=1)
        load = g["load"][()]
    np.testing.assert_allclose(fs[:, 0], ff[:, 0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fs[:, 0], -load, rtol=1e-12, atol=1e-12)
    assert np.all(fs[:, 1:] == 0.0)
