"""Files written whole or not at all: a new file beside the old one, renamed over it."""
import contextlib
import os
import tempfile


def replace_bytes(path: str, data: bytes, mode: int) -> None:
    """
    Write `data` to `path` whole or not at all, with permissions `mode`.

    The bytes go to a new file beside `path` under a fresh name made with O_EXCL (a link
    planted under a fixed temporary name would be written through), which is then renamed
    over `path`: a link planted as `path` is replaced, never written through. A write that
    fails (a full disk, a file size limit) leaves `path` as it was and the new file removed;
    the OSError is raised.

    Parameters
    ----------
    path : str
        The file to write.
    data : bytes
        All it holds.
    mode : int
        Its permissions (``0o666 & ~umask`` as a new file gets them).

    """
    directory, name = os.path.split(os.path.abspath(path))
    descriptor, temporary = tempfile.mkstemp(prefix=f'.{name}.', suffix='.tmp', dir=directory)
    try:
        os.fchmod(descriptor, mode)
        with open(descriptor, 'wb') as stream:
            stream.write(data)
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        raise


def replace_text(path: str, text: str, mode: int) -> None:
    """
    Write `text` (UTF-8) to `path` whole or not at all, with permissions `mode`.

    As :func:`replace_bytes` writes its bytes.
    """
    replace_bytes(path, text.encode('utf-8'), mode)


def new_file_mode() -> int:
    """Return the permissions a new file gets: ``0o666`` less the process's umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask
