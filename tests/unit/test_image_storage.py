"""The image cache drops the build images whose archives it no longer keeps."""

from __future__ import annotations

from pathlib import Path

from local_cluster.image import BUILD_REPOSITORY, stale_build_tags


def test_only_build_images_without_an_archive_are_stale(tmp_path: Path) -> None:
    kept = [tmp_path / "cnmpc-fleet-aaaa000011112222.tar", tmp_path / "cnmpc-fleet-bbbb.tar"]
    listing = "\n".join(
        [
            f"{BUILD_REPOSITORY}   aaaa000011112222",
            f"{BUILD_REPOSITORY}   cccc000011112222",
            "<none>   <none>",
            "localhost/cnmpc-fleet-base   bookworm",
            f"{BUILD_REPOSITORY} bbbb",
            "",
        ]
    )
    assert stale_build_tags(listing, kept) == [f"{BUILD_REPOSITORY}:cccc000011112222"]


def test_nothing_is_stale_in_an_empty_storage(tmp_path: Path) -> None:
    assert stale_build_tags("", []) == []
