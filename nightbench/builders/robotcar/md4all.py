"""md4all's RobotCar test benchmark (ICCV 2023; github md4all/md4all, commit 1cb9300): its sequences and labels,
its crop, and its test split files (docs/builder_robotcar.md, "md4all's RobotCar test set").

md4all reads ``<splits>/<sequence>_test.txt`` for both sequences, day first (``data/robotcar/robotcar_dataset.py``
lines 22, 57 and 69-71); the first space-separated token of each line is the image timestamp (lines 44-46, and
``data/robotcar/precompute_depth_gt.py`` line 60). md4all hands these files to registered users only (README.md
line 101: the Google Form), so nightbench ships none and reads the user's copies.
"""

from __future__ import annotations

from pathlib import Path

from nightbench import facts
from nightbench.errors import NightbenchError
from nightbench.io.structured import read_text

DAY, NIGHT = facts.ROBOTCAR_DAY_SEQUENCE, facts.ROBOTCAR_NIGHT_SEQUENCE
# robotcar_dataset.py:22 ``scenes_to_weather``: the order is md4all's (day first), the labels its weather labels.
SEQUENCES: dict[str, str] = {DAY: "day-clear", NIGHT: "night-clear"}
# md4all's crop of the 1280x960 images and GT: the top 1280x768, the car's hood removed (nightbench.facts).
CROP = facts.MD4ALL_ROBOTCAR_CROP


def split_file(splits_dir: str | Path, sequence: str) -> Path:
    """md4all's test split file of ``sequence`` in the folder the user gives (``--md4all-splits DIR``)."""
    return Path(splits_dir) / f"{sequence}_test.txt"


def read_test_split(path: str | Path) -> list[int]:
    """The image timestamps (int microseconds) of an md4all test split file, in file order.

    A line is ``<timestamp>`` or ``<timestamp> <anything>`` (md4all keeps the first space-separated token and
    ignores the rest); blank lines are skipped. A missing file, a line whose first token is not an integer, a
    duplicated timestamp or a file without timestamps is an error naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise NightbenchError("md4all test split file does not exist (md4all distributes <sequence>_test.txt to "
                              "registered users; see docs/builder_robotcar.md)", path)
    timestamps: list[int] = []
    for lineno, line in enumerate(read_text(path, "md4all test split file").splitlines(), 1):
        if not line.strip():
            continue
        token = line.strip().split()[0]
        if not (token.isascii() and token.isdigit()):
            raise NightbenchError(f"line {lineno} does not start with an image timestamp (md4all's "
                                  f"'<timestamp> ...' lines): {line.strip()[:60]!r}", path)
        timestamps.append(int(token))
    if not timestamps:
        raise NightbenchError("md4all test split file lists no timestamps", path)
    if len(set(timestamps)) != len(timestamps):
        seen: set[int] = set()
        dup = next(t for t in timestamps if t in seen or seen.add(t))
        raise NightbenchError(f"timestamp {dup} is listed twice", path)
    return timestamps
