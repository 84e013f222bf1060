"""The suite's own rules (README, "Testing"), checked where a check is possible."""


def test_tmp_path_does_not_hold_the_test_name_truncated_directory(tmp_path, request):
    """conftest's tmp_path: an error match on "truncated" or "directory" cannot match the path."""
    assert tmp_path.is_dir() and not any(tmp_path.iterdir())
    for word in ("truncated", "directory", "test_tmp_path"):
        assert word not in str(tmp_path)
