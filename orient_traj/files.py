"""Files written whole or not at all: a new file beside the old one, renamed over it."""
import contextlib
import os
import tempfile


def replace_text(path: str, text: str, mode: int) -> None:
    """
    Write `text` (UTF-8) to `path` whole or not at all, with permissions `mode`.

    The text goes to a new file beside `path` under a fresh name made with O_EXCL (a link
    planted under a fixed temporary name would be written through), which is then renamed
    over `path`. A write that fails (a full disk, a file size limit) leaves `path` as it
    was and the new file removed; the OSError is raised.
    """
    directory, name = os.path.split(os.path.abspath(path))
    descriptor, temporary = tempfile.mkstemp(prefix=f'.{name}.', suffix='.tmp', dir=directory)
    try:
        os.fchmod(descriptor, mode)
        with open(descriptor, 'w', encoding='utf-8') as stream:
            stream.write(text)
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        raise
