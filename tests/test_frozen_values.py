"""Frozen dataclasses validate and never rewrite themselves: factories make final values, constructors check them."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

import needlebend as nb
from needlebend._checks import readonly
from needlebend.experiments.simulator import Layer, Tissue
from needlebend.imaging.region import ScanRegion
from needlebend.imaging.sequence import ImageSequence
from needlebend.model.lumped import LumpedModel
from needlebend.model.nonholonomic import NonholonomicModel
from needlebend.model.observations import Observation, ObservationSet, ReferenceAxis
from needlebend.model.path_memory import PathMemoryModel

NEEDLE = nb.PAPER_NEEDLE


def test_lumped_memo_is_per_instance_and_out_of_equality_hash_and_pickle_state():
    a = LumpedModel(NEEDLE)
    y = a.tip_deflection(0.14, 1.47, 1500.0, 1.5)
    assert a._cache  # the call memoised something
    b = dataclasses.replace(a)
    assert b._cache == {} and b._cache is not a._cache and LumpedModel(NEEDLE)._cache is not b._cache
    assert a == b and hash(a) == hash(b) and {a: 1}[b] == 1  # usable as a key whatever the memo holds
    c = pickle.loads(pickle.dumps(b))
    assert c == a and c._cache is not b._cache and c.tip_deflection(0.14, 1.47, 1500.0, 1.5) == y
    assert "_cache" not in repr(a)
    s = a.joint_arc_from_tip
    s[:] = 0.0  # the caller's copy: the model's own arcs are unchanged
    assert np.array_equal(a.joint_arc_from_tip, NEEDLE.length / 50 * np.arange(1, 51))


def test_reference_axis_make_normalises_and_the_constructor_only_checks():
    ax = ReferenceAxis.make([0, 1e-3], [3.0, 4.0])
    assert np.array_equal(ax.direction, [0.6, 0.8]) and ax.entry.dtype == float
    assert not ax.entry.flags.writeable and not ax.direction.flags.writeable
    assert ReferenceAxis(ax.entry, ax.direction).dim == 2
    with pytest.raises(ValueError, match=r"^direction must be a unit vector; build with ReferenceAxis.make"):
        ReferenceAxis(ax.entry, readonly(ax.direction * 2))
    with pytest.raises(ValueError, match=r"^entry must be a read-only 1-D float array \(got list\); build with Ref"):
        ReferenceAxis([0.0, 0.0], ax.direction)
    with pytest.raises(ValueError, match="direction must be a non-zero vector"):
        ReferenceAxis.make([0.0, 0.0], [0.0, 0.0])


def test_observation_constructors_sort_and_freeze_and_direct_input_is_checked():
    mine = [0.09, 0.02, 0.05]
    o = Observation.shape(0.1, mine, [3e-4, 0.0, 1e-4], sd=1)
    assert o.axial.tolist() == [0.02, 0.05, 0.09] and o.lateral.tolist() == [0.0, 1e-4, 3e-4]
    assert not o.axial.flags.writeable and isinstance(o.sd, float) and mine == [0.09, 0.02, 0.05]
    assert Observation(o.kind, o.depth, o.axial, o.lateral, o.sd).n_points == 3  # final values pass as they are
    with pytest.raises(ValueError, match=r"^axial must be a read-only 1-D float array \(got list\)"):
        Observation("tip", 0.05, [0.05], [1e-3])
    with pytest.raises(ValueError, match=r"^depth must be a float, m \(got int\)"):
        Observation("shape", 1, o.axial, o.lateral)
    with pytest.raises(ValueError, match="^axial must be in increasing order"):
        Observation("shape", 0.1, o.axial[::-1], o.lateral)
    with pytest.raises(ValueError, match=r"^observations must be a tuple of Observation \(got list\)"):
        ObservationSet([o])
    assert len(ObservationSet((o,))) == 1


def test_path_models_take_a_tuple_of_floats_as_flips_and_nothing_writes_into_them():
    for cls in (PathMemoryModel, NonholonomicModel):
        m = cls(NEEDLE, flips=(0.05, 0.09))
        assert m.flips == (0.05, 0.09) and hash(m) == hash(cls(NEEDLE, flips=(0.05, 0.09)))
        with pytest.raises(ValueError, match=r"^flips must be a tuple of floats, insertion depths in m \(got \[0.05\]\)"):
            cls(NEEDLE, flips=[0.05])
        with pytest.raises(ValueError, match=r"flips must be strictly increasing"):
            cls(NEEDLE, flips=(0.09, 0.05))
    pm = PathMemoryModel(NEEDLE, boundary=np.float64(0.05))
    assert pm.boundary == 0.05 and dataclasses.replace(pm, boundary=None).boundary is None


def test_image_sequence_make_normalises_and_the_constructor_only_checks():
    ts = [0.0, 0.05]
    seq = ImageSequence.make(np.zeros((2, 4, 5), np.uint8), spacing_m=[1e-4, 2e-4], timestamps_s=ts,
                             transforms_mm={"T": np.tile(np.eye(4), (2, 1, 1))}, fields={"a": 1})
    assert seq.spacing_m == (1e-4, 2e-4) and seq.origin_m == (0.0, 0.0) and seq.fields["a"] == "1"
    assert seq.frame_ok.tolist() == [True, True] and seq.transform_ok["T"].tolist() == [True, True]
    assert not seq.timestamps_s.flags.writeable and not seq.frames.flags.writeable
    with pytest.raises(TypeError):
        seq.fields["b"] = "2"
    again = ImageSequence(*(getattr(seq, f.name) for f in dataclasses.fields(seq)))  # final values pass
    assert again.n_frames == 2
    with pytest.raises(ValueError, match=r"^frames must be a read-only 3-D array \(got a writeable uint8 array\); "
                                         r"build with ImageSequence.make"):
        ImageSequence(np.zeros((2, 4, 5), np.uint8))
    with pytest.raises(ValueError, match=r"^spacing_m must be a tuple of floats"):
        dataclasses.replace(seq, spacing_m=[1e-4, 1e-4])


def test_tissue_and_scan_region_check_their_input():
    layer = Layer(0.0, 1e6, 1.0)
    with pytest.raises(ValueError, match=r"^layers must be a tuple of Layer \(got list\); pass tuple\(layers\)"):
        Tissue([layer])
    with pytest.raises(ValueError, match=r"^modulus_grid must be a float ndarray \(got list\)"):
        Tissue((layer,), modulus_grid=[0.0, 1.0], modulus_factor=np.array([1.0, 1.0]))
    t = Tissue((layer,), modulus_grid=np.array([0.0, 1.0]), modulus_factor=np.array([1.0, 2.0]))
    assert t.layers == (layer,)
    with pytest.raises(ValueError, match=r"^mask must be a 2-D bool array \(got int64\)"):
        ScanRegion("image", (0, 0, 2, 2), np.ones((2, 2), dtype=np.int64))
    assert ScanRegion("image", (0, 0, 2, 2), np.ones((2, 2), dtype=bool)).mask.all()
