import pickle

import numpy as np
import pytest

from swam_pipeline.datasets.safe_pickle import load_pickle
from swam_pipeline.errors import InputError


class _RunsCode:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.marker}",))


def test_plain_data_and_numpy_arrays_load(tmp_path):
    data = {
        "position": np.arange(6.0).reshape(3, 2),
        "yaw": np.zeros(3, np.float32),
        "meta": [1, 2.5, "x", (True, None)],
    }
    for protocol in (2, 4, 5):
        path = tmp_path / f"p{protocol}.pkl"
        path.write_bytes(pickle.dumps(data, protocol=protocol))
        loaded = load_pickle(path)
        np.testing.assert_array_equal(loaded["position"], data["position"])
        assert loaded["yaw"].dtype == np.float32
        assert loaded["meta"] == data["meta"]


def test_malicious_pickle_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "traj_data.pkl"
    path.write_bytes(pickle.dumps({"position": _RunsCode(marker)}))
    with pytest.raises(InputError, match=r"traj_data.pkl: unsafe pickle \(refused to construct posix.system\)"):
        load_pickle(path)
    assert not marker.exists()


def test_arbitrary_class_is_refused(tmp_path):
    path = tmp_path / "x.pkl"
    path.write_bytes(pickle.dumps(_RunsCode("unused").__class__))
    with pytest.raises(InputError, match="refused to construct"):
        load_pickle(path)


def test_truncated_and_missing_pickles_name_the_file(tmp_path):
    path = tmp_path / "t.pkl"
    path.write_bytes(pickle.dumps({"position": np.zeros((4, 2))})[:-7])
    with pytest.raises(InputError, match="t.pkl: unreadable pickle"):
        load_pickle(path)
    with pytest.raises(InputError, match="nope.pkl: file not found"):
        load_pickle(tmp_path / "nope.pkl")


def test_a_pickle_whose_allowed_builder_raises_is_one_line(tmp_path):
    import pytest

    from swam_pipeline.datasets.safe_pickle import load_pickle
    from swam_pipeline.errors import InputError

    path = tmp_path / "codec.pkl"
    # _codecs.encode (which protocol-2 pickles of bytes use) with a codec that does not exist: LookupError
    path.write_bytes(b"c_codecs\nencode\n(Vx\nVno-such-codec\ntR.")
    with pytest.raises(InputError, match="codec.pkl"):
        load_pickle(path)
