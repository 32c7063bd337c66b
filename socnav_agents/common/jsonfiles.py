"""Reading a JSON file with one clear error for each way it can fail (no torch here)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def read_json(path: str | Path, error: type[Exception], missing: str, unreadable: str) -> Any:
    """The JSON value in ``path``.

    Args:
        path: the file.
        error: the exception class to raise (e.g. ``ValueError``, ``CheckpointError``).
        missing: the message when there is no file.
        unreadable: the message's start when the file cannot be read, is not UTF-8 or not JSON
            (``": <the reason>"`` is appended).

    Raises:
        error: as above (the original exception not chained: the message says it all).
    """
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(missing) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise error(f"{unreadable}: {e}") from None
