"""pytest_plugin.py: the ``ftcbf_run`` fixture, the ``ftcbf_scene`` marker, and what
``pytest --ftcbf-scenes DIR`` collects (the scene files of DIR only, unless test paths are named too)."""

from __future__ import annotations

import textwrap

import pytest

from scene_texts import SAFE_SCENE, UNSAFE_SCENE

pytest_plugins = ["pytester"]


def test_plugin_fixture_caches_and_passes_on_a_safe_scene(pytester):
    pytester.makefile(".toml", safe=SAFE_SCENE)
    pytester.makepyfile(textwrap.dedent("""
        import ftcbf_mj as fm
        SEEN = []

        def test_safe(ftcbf_run):
            r = ftcbf_run("safe.toml")
            SEEN.append(r)
            fm.assert_safe(r, margin=0.05)

        def test_arrives(ftcbf_run):
            r = ftcbf_run("safe.toml")
            assert r is SEEN[0], "the second test must reuse the cached run"
            fm.assert_arrives(r)
            fm.assert_inputs_within_limits(r)
            fm.assert_no_contacts(r)

        import pytest

        @pytest.mark.ftcbf_scene("safe.toml", engine="ideal")
        def test_marker(ftcbf_result):
            assert ftcbf_result.ok
    """))
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(passed=3)


def test_plugin_failure_names_pair_time_and_margin(pytester):
    pytester.makefile(".toml", unsafe=UNSAFE_SCENE)
    pytester.makepyfile(textwrap.dedent("""
        import ftcbf_mj as fm

        def test_unsafe(ftcbf_run):
            fm.assert_safe(ftcbf_run("unsafe.toml"), margin=0.05)
    """))
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*unsafe: agent_0 and agent_1 came * m apart at t = * s; required >= 0.550 m*"])


def test_plugin_checks_a_folder_of_scenes(pytester):
    folder = pytester.mkdir("my_scenes")
    (folder / "good.toml").write_text(SAFE_SCENE)
    (folder / "bad.toml").write_text(UNSAFE_SCENE)
    result = pytester.runpytest("-p", "no:cacheprovider", "--ftcbf-scenes", str(folder), "-v")
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(["*bad.toml*", "*agent_0 and agent_1 came*"])


# --------------------------------------------------------------------------------------
# collection with --ftcbf-scenes
# --------------------------------------------------------------------------------------


FAILING_TEST = textwrap.dedent("""
    def test_must_not_be_collected():
        assert False, "collected a test file although only --ftcbf-scenes was given"
""")


def _scene_folder(pytester: pytest.Pytester, name: str = "my_scenes") -> None:
    folder = pytester.mkdir(name)
    (folder / "good.toml").write_text(SAFE_SCENE)


def _collected(result: pytest.RunResult) -> list[str]:
    """Node ids printed by ``--collect-only -q``."""
    return [line.strip() for line in result.outlines if "::" in line]


def test_scenes_only_skips_the_test_files_of_the_current_folder(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_here=FAILING_TEST)
    _scene_folder(pytester)
    result = pytester.runpytest("-p", "no:cacheprovider", "--ftcbf-scenes", "my_scenes")
    result.assert_outcomes(passed=1)
    assert "test_must_not_be_collected" not in result.stdout.str()


def test_a_copy_of_a_test_file_in_a_subfolder_does_not_break_collection(pytester: pytest.Pytester) -> None:
    # Two test_dup.py without __init__.py: collecting both dies with "import file mismatch".
    pytester.makepyfile(test_dup=FAILING_TEST)
    sub = pytester.mkdir("copy")
    (sub / "test_dup.py").write_text(FAILING_TEST)
    _scene_folder(pytester)
    result = pytester.runpytest("-p", "no:cacheprovider", "--ftcbf-scenes", "my_scenes", "--collect-only", "-q")
    assert result.ret == pytest.ExitCode.OK, result.stdout.str()
    assert "import file mismatch" not in result.stdout.str()
    assert _collected(result) == ["my_scenes/good.toml::good"]


def test_scene_folders_replace_testpaths(pytester: pytest.Pytester) -> None:
    pytester.makeini("[pytest]\ntestpaths = tests\n")
    tests = pytester.mkdir("tests")
    (tests / "test_suite.py").write_text(FAILING_TEST)
    _scene_folder(pytester)
    result = pytester.runpytest("-p", "no:cacheprovider", "--ftcbf-scenes", "my_scenes", "--collect-only", "-q")
    assert result.ret == pytest.ExitCode.OK, result.stdout.str()
    assert _collected(result) == ["my_scenes/good.toml::good"]


def test_test_modules_inside_the_scene_folder_are_not_collected(pytester: pytest.Pytester) -> None:
    _scene_folder(pytester)
    (pytester.path / "my_scenes" / "test_inside.py").write_text(FAILING_TEST)
    nested = pytester.mkdir("my_scenes/more")
    (nested / "other.toml").write_text(SAFE_SCENE)
    result = pytester.runpytest("-p", "no:cacheprovider", "--ftcbf-scenes", "my_scenes", "--collect-only", "-q")
    assert result.ret == pytest.ExitCode.OK, result.stdout.str()
    assert sorted(_collected(result)) == ["my_scenes/good.toml::good", "my_scenes/more/other.toml::other"]


def test_named_test_paths_are_collected_beside_the_scenes(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_mine="def test_mine():\n    pass\n")
    pytester.makepyfile(test_other=FAILING_TEST)
    _scene_folder(pytester)
    result = pytester.runpytest("-p", "no:cacheprovider", "test_mine.py", "--ftcbf-scenes", "my_scenes",
                                "--collect-only", "-q")
    assert result.ret == pytest.ExitCode.OK, result.stdout.str()
    assert sorted(_collected(result)) == ["my_scenes/good.toml::good", "test_mine.py::test_mine"]


def test_two_scene_folders_are_both_collected(pytester: pytest.Pytester) -> None:
    _scene_folder(pytester, "a")
    _scene_folder(pytester, "b")
    pytester.makepyfile(test_here=FAILING_TEST)
    result = pytester.runpytest("-p", "no:cacheprovider", "--ftcbf-scenes", "a", "--ftcbf-scenes", "b",
                                "--collect-only", "-q")
    assert result.ret == pytest.ExitCode.OK, result.stdout.str()
    assert sorted(_collected(result)) == ["a/good.toml::good", "b/good.toml::good"]


def test_without_the_option_toml_files_are_not_scene_tests(pytester: pytest.Pytester) -> None:
    _scene_folder(pytester)
    pytester.makepyfile(test_mine="def test_mine():\n    pass\n")
    result = pytester.runpytest("-p", "no:cacheprovider", "--collect-only", "-q")
    assert _collected(result) == ["test_mine.py::test_mine"]


def test_a_scene_folder_that_is_not_a_folder_is_a_usage_error(pytester: pytest.Pytester) -> None:
    result = pytester.runpytest("-p", "no:cacheprovider", "--ftcbf-scenes", "nowhere")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*--ftcbf-scenes: nowhere is not a folder*"])
