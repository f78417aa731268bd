"""Progress bars: tqdm's (a widget in a notebook, text elsewhere), off wherever tqdm's own
switch ``TQDM_DISABLE`` is set. tqdm's notebook bar does not read that variable, and the
course site's build sets it: on a static page a bar stays frozen at its first frame."""

from __future__ import annotations

import os

from tqdm.auto import tqdm as _tqdm


def _disabled() -> bool:
    return bool(os.environ.get("TQDM_DISABLE"))  # set to anything: off, as tqdm's own bar reads it


class tqdm(_tqdm):  # noqa: N801 (the name every caller knows)
    """:class:`tqdm.auto.tqdm`, disabled where ``TQDM_DISABLE`` says so."""

    def __init__(self, *args, **kwargs) -> None:
        if _disabled():
            kwargs["disable"] = True
        super().__init__(*args, **kwargs)
