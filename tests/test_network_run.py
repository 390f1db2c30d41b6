"""A network of one's own (specimen.network = a mesh file) runs like the same specimen
given as positions: the run through the mesh file equals the run from the positions."""
import numpy as np
import pytest

from ncdtruss import Config, InputError, run
from ncdtruss.bonds import initial_bonds, interaction_radius
from ncdtruss.driver import make_specimen
from ncdtruss.io.mesh import write_network
from ncdtruss.specimen import write_positions


def _default_specimen_as_files(tmp_path, fmt):
    cfg = Config().validate()
    sp = make_specimen(cfg)
    b = initial_bonds(sp.positions, sp.period0, interaction_radius(1.1, 1, 1))
    pos = tmp_path / "positions.csv"
    write_positions(str(pos), sp)
    mesh = tmp_path / f"network.{fmt}"
    write_network(str(mesh), sp.positions, sp.period0, b.i, b.j, b.shift, b.d0, bottom=sp.bottom, top=sp.top)
    return pos, mesh, len(b)


@pytest.mark.parametrize("fmt", ["vtu", "msh"])
def test_the_same_specimen_as_positions_and_as_a_mesh_gives_the_same_run(tmp_path, fmt):
    pos, mesh, nbonds = _default_specimen_as_files(tmp_path, fmt)
    a_cfg, b_cfg = Config(), Config()
    a_cfg.specimen.positions = str(pos)
    b_cfg.specimen.network = str(mesh)
    for cfg in (a_cfg, b_cfg):
        cfg.load.increments = 30
    a, b = run(a_cfg), run(b_cfg)
    assert a.summary["initial_bonds"] == b.summary["initial_bonds"] == nbonds
    assert a.summary["detachments"] > 10 and a.summary["attachments"] > 10   # events happened
    for c in a.records:
        assert np.array_equal(a.records[c], b.records[c]), c
    for c in a.events:
        assert np.array_equal(a.events[c], b.events[c]), c


def test_a_network_run_keeps_its_own_rest_lengths(tmp_path):
    """A network whose rest lengths are all 0.1% shorter than its lengths contracts at
    zero load: the period of the first equilibrium is ~0.999 L0 (not exactly: the bottom
    row is held in y), and the bonds keep the file's rest lengths."""
    _, mesh, _ = _default_specimen_as_files(tmp_path, "vtu")
    from ncdtruss.io.mesh import read_network

    net = read_network(str(mesh))
    write_network(str(tmp_path / "pre.vtu"), net.positions, net.period, net.i, net.j, net.shift, net.d0 * 0.999,
                  bottom=net.bottom, top=net.top)
    cfg = Config()
    cfg.specimen.network = str(tmp_path / "pre.vtu")
    cfg.load.increments = 2
    res = run(cfg)
    assert res["bonds"][0] == len(net)
    assert res["L"][0] == pytest.approx(0.999 * net.period, rel=2e-4)
    assert abs(res["L"][0] - 0.999 * net.period) > 0 and res["U"][0] > 0


def test_bad_network_settings_are_clear_errors(tmp_path):
    cfg = Config()
    cfg.specimen.network = str(tmp_path / "missing.vtu")
    with pytest.raises(InputError, match="missing.vtu"):
        run(cfg)
    cfg.specimen.positions = "p.csv"
    with pytest.raises(InputError, match="specimen.network.*not both"):
        cfg.validate()


def test_cell_data_of_the_wrong_length_is_an_input_error(tmp_path):
    import meshio

    from ncdtruss.io.mesh import network_from_mesh

    pts = [[0.5, 0.5, 0], [1.5, 0.5, 0], [0.5, 1.5, 0], [1.5, 1.5, 0]]
    lines = [[0, 1], [0, 2], [1, 3], [2, 3], [0, 3]]
    m = meshio.Mesh(pts, [("line", lines)])
    m.cell_data["d0"] = [np.ones(3)]      # meshio checks lengths only when it builds a Mesh
    with pytest.raises(InputError, match="cell data 'd0' has 3 values for the 5 line cells"):
        network_from_mesh(m, period=4.0)
