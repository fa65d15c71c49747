"""Arrays kept on disk under a key (`data.support.kept`)."""

import numpy as np

from mirror_neurons.data.support.kept import keep, kept_path, read_kept


def test_a_kept_file_is_read_back_only_as_the_arrays_it_was_kept_with(tmp_path):
    path = kept_path(tmp_path, "/frames/a.avi", [1, 5, 9], {"crop_size": 32})
    assert path == kept_path(tmp_path, "/frames/a.avi", [1, 5, 9], {"crop_size": 32})
    assert path != kept_path(tmp_path, "/frames/a.avi", [1, 6, 9], {"crop_size": 32})
    assert read_kept(path, ("values", "found")) is None  # missing
    values, found = np.arange(6, dtype=np.float32).reshape(3, 2), np.array([True, False, True])
    keep(path, values=values, found=found)
    kept = read_kept(path, ("values", "found"))
    np.testing.assert_array_equal(kept["values"], values)
    np.testing.assert_array_equal(kept["found"], found)
    assert read_kept(path, ("landmarks", "scores")) is None  # other arrays
    path.write_bytes(b"not a numpy file")
    assert read_kept(path, ("values", "found")) is None
    np.savez(path, values=np.array([{"a": 1}], dtype=object), found=found)  # a pickle inside
    assert read_kept(path, ("values", "found")) is None
