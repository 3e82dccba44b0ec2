import subprocess
import sys
import textwrap

import pytest

from service.api.warm import release_start_up_pages, smaps_mappings

SMAPS = """\
7f00aa000000-7f00aa365000 r--p 00000000 fe:00 5350967                    /venv/lib/libllvmlite.so
Size:               3476 kB
Rss:                3476 kB
Private_Dirty:         0 kB
Anonymous:             0 kB
Swap:                  0 kB
VmFlags: rd mr mw me sd
7f00aa365000-7f00af394000 r-xp 00365000 fe:00 5350967                    /venv/lib/libllvmlite.so
Size:              82108 kB
Rss:               75564 kB
Private_Dirty:         0 kB
Anonymous:             0 kB
Swap:                  0 kB
7f00af394000-7f00af395000 r-xp 00365000 fe:00 5350967                    /venv/lib/lib with space.so
Rss:                   4 kB
Private_Dirty:         0 kB
Anonymous:             0 kB
Swap:                  0 kB
7f00b0000000-7f00b01c5000 r--p 09677000 fe:00 5350967                    /venv/lib/libllvmlite.so
Rss:                1792 kB
Private_Dirty:      1792 kB
Anonymous:          1792 kB
Swap:                  0 kB
7f00b01c5000-7f00b01ee000 rw-p 0983c000 fe:00 5350967                    /venv/lib/libllvmlite.so
Rss:                 156 kB
Private_Dirty:         0 kB
Anonymous:             0 kB
Swap:                  0 kB
7f00b1000000-7f00b2000000 r-xp 00000000 fe:00 5350968                    /venv/lib/unused.so
Rss:                   0 kB
Private_Dirty:         0 kB
Anonymous:             0 kB
Swap:                  0 kB
7f00b3000000-7f00b4000000 r--p 00000000 00:01 12                         /dev/zero
Rss:                  16 kB
Private_Dirty:         0 kB
Anonymous:             0 kB
Swap:                  0 kB
7f00b5000000-7f00b6000000 r--p 00000000 fe:00 5350969                    /tmp/gone.so (deleted)
Rss:                  16 kB
Private_Dirty:         0 kB
Anonymous:             0 kB
Swap:                  0 kB
7f00b7000000-7f00b8000000 rw-p 00000000 00:00 0                          [heap]
Rss:               84000 kB
Private_Dirty:     84000 kB
Anonymous:         84000 kB
Swap:                  0 kB
7f00bb000000-7f00bc000000 r--p 00000000 fe:00 5350970                    /venv/lib/swapped.so
Rss:                  16 kB
Private_Dirty:         0 kB
Anonymous:             0 kB
Swap:                  8 kB
7f00b9000000-7f00ba000000 r--p 00000000 00:00 0
Rss:                  64 kB
Private_Dirty:         0 kB
Anonymous:             0 kB
Swap:                  0 kB
"""


def test_only_read_only_file_pages_the_process_never_wrote_are_released():
    mappings = smaps_mappings(SMAPS)
    assert len(mappings) == 11
    assert mappings[1].kib == {
        "Size": 82108,
        "Rss": 75564,
        "Private_Dirty": 0,
        "Anonymous": 0,
        "Swap": 0,
    }
    assert mappings[2].path == "/venv/lib/lib with space.so"
    released = [(m.permissions, m.path) for m in mappings if m.clean_file_pages]
    assert released == [
        ("r--p", "/venv/lib/libllvmlite.so"),
        ("r-xp", "/venv/lib/libllvmlite.so"),
        ("r-xp", "/venv/lib/lib with space.so"),
    ]  # not: relocated data (written), writable data, nothing resident, a device, a deleted
    # file, the heap, pages in swap (written once), an anonymous mapping


def test_a_mapping_whose_page_counts_are_missing_is_kept():
    header = SMAPS.splitlines()[0]
    assert not smaps_mappings(header)[0].clean_file_pages


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc/self/smaps is Linux's")
def test_released_pages_read_back_the_same_and_the_process_holds_fewer():
    # In a process of its own: the libraries' pages are dropped, then used again.
    script = textwrap.dedent(
        """
        import numpy as np
        from service.open3d_lean import o3d
        from service.api.warm import release_start_up_pages

        def rss():
            for line in open("/proc/self/smaps_rollup"):
                if line.startswith("Rss:"):
                    return int(line.split()[1])

        def work():
            rng = np.random.default_rng(0)
            pts = rng.normal(size=(2000, 3))
            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
            cloud.estimate_normals()
            return np.linalg.svd(pts, full_matrices=False)[1], np.asarray(cloud.normals)

        before = work()
        resident = rss()
        dropped = release_start_up_pages()
        after_drop = rss()
        again = work()
        assert dropped > 0, dropped
        assert after_drop < resident, (after_drop, resident)
        assert all(np.array_equal(a, b) for a, b in zip(before, again))
        print("ok", dropped)
        """
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("ok")


def test_without_proc_nothing_is_released(tmp_path):
    assert release_start_up_pages(str(tmp_path / "no-smaps")) == 0


def test_mappings_of_files_that_are_not_there_are_skipped_and_the_release_is_logged(
    tmp_path, caplog
):
    smaps = tmp_path / "smaps"
    smaps.write_text(SMAPS)  # its paths name no file on this machine: nothing is asked of madvise
    with caplog.at_level("INFO", logger="service.api.warm"):
        assert release_start_up_pages(str(smaps)) == 0
    assert "0 MiB of the libraries' start-up pages dropped" in caplog.text
