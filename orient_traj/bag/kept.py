"""
The records a bag reader keeps in memory, bounded one by one and for the whole bag.

A schema or channel record is kept for as long as the bag is open, and so is a metadata
record: each is refused before it is read if longer than its bound
(:data:`MAX_DEFINITION_BYTES`, :data:`MAX_METADATA_RECORD_BYTES`), and the bag's files
together may keep at most :data:`MAX_DEFINITIONS_BYTES` of schema and channel records and
:data:`MAX_METADATA_BYTES` of metadata records, each counted with what its objects cost
beyond its bytes.  Past a bound the answer is one :class:`~orient_traj.bag.errors.BagError`
line naming the file, the record and its byte, the rule and the value.

"""
from mcap.opcode import Opcode
from orient_traj.bag.errors import BagError

#: What one record kept costs beyond its bytes (its record object and the entry that holds
#: it, about 400 bytes), so that millions of empty records count as what they take.
RECORD_OVERHEAD = 512
#: The longest schema or channel record kept, in bytes (a ROS 2 message definition with all
#: its dependencies is tens of kilobytes).
MAX_DEFINITION_BYTES = 4 * 2 ** 20
#: The most bytes of schema and channel records kept for a bag, each counted with
#: :data:`RECORD_OVERHEAD`.
MAX_DEFINITIONS_BYTES = 64 * 2 ** 20
#: The longest metadata record read, in bytes (the ``rosbag2`` record holds a
#: ``metadata.yaml``, itself at most 4 MiB).
MAX_METADATA_RECORD_BYTES = 4 * 2 ** 20
#: What one key and value of a metadata record cost beyond their bytes: two string objects
#: and a dictionary entry, about 90 bytes.
ENTRY_OVERHEAD = 96
#: The most bytes of metadata records read for a bag, each counted with
#: :data:`RECORD_OVERHEAD` and :data:`ENTRY_OVERHEAD` a key.
MAX_METADATA_BYTES = 64 * 2 ** 20

_LONGEST: dict[int, int] = {
    Opcode.SCHEMA: MAX_DEFINITION_BYTES, Opcode.CHANNEL: MAX_DEFINITION_BYTES,
    Opcode.METADATA: MAX_METADATA_RECORD_BYTES}


def check_length(label: str, offset: int, opcode: int, length: int, where: str = '') -> None:
    """
    Refuse before it is read a schema, channel or metadata record longer than its bound.

    Parameters
    ----------
    label : str
        The file, as messages show it.
    offset : int
        The record's byte in the file (or in its chunk, `where` saying which).
    opcode : int
        The record's opcode; other records than those three pass.
    length : int
        The record's length in bytes, as its head says.
    where : str, optional
        Appended to the byte: `` (in the chunk at byte N)``.

    Raises
    ------
    BagError
        ``<file>: <kind> record at byte N: must be at most M bytes, got L``.

    """
    longest = _LONGEST.get(opcode)
    if longest is not None and length > longest:
        raise BagError(f'{label}: {Opcode(opcode).name.lower()} record at byte {offset}{where}: '
                       f'must be at most {longest} bytes, got {length}')


def metadata_cost(length: int, entries: int) -> int:
    """Return what a metadata record of `length` bytes and `entries` keys counts for."""
    return length + RECORD_OVERHEAD + ENTRY_OVERHEAD * entries


class Kept:
    """
    The bytes of the records kept by the files of one bag, against the bounds for a bag.

    Attributes
    ----------
    definitions, metadata : int
        What the schema and channel records, and the metadata records, count for now.

    """

    def __init__(self) -> None:
        self.definitions = 0
        self.metadata = 0

    def define(self, label: str, what: str, offset: int, cost: int, where: str = '') -> None:
        """
        Count `cost` more bytes of schema and channel records, or refuse them.

        Parameters
        ----------
        label : str
            The file, as messages show it.
        what : str
            ``'schema'`` or ``'channel'``.
        offset : int
            The record's byte.
        cost : int
            What it adds (negative: what it frees).
        where : str, optional
            Appended to the byte.

        Raises
        ------
        BagError
            If the bag's records would then count for more than :data:`MAX_DEFINITIONS_BYTES`.

        """
        if self.definitions + cost > MAX_DEFINITIONS_BYTES:
            raise BagError(f'{label}: {what} record at byte {offset}{where}: the schema and '
                           f'channel records of a bag must hold at most {MAX_DEFINITIONS_BYTES} '
                           f'bytes in all (each counted with {RECORD_OVERHEAD} more), got more')
        self.definitions += cost

    def read_metadata(self, label: str, what: str, offset: int, cost: int) -> None:
        """
        Count `cost` more bytes of metadata records, or refuse them.

        Parameters and errors as for :meth:`check_metadata`.

        """
        self.check_metadata(label, what, offset, cost)
        self.metadata += cost

    def check_metadata(self, label: str, what: str, offset: int, cost: int) -> None:
        """
        Refuse `cost` more bytes of metadata records if the bag's would then be too many.

        Parameters
        ----------
        label : str
            The file, as messages show it.
        what : str
            ``'metadata'``, or ``'metadata index'`` when an index promises records to come.
        offset : int
            The record's byte.
        cost : int
            What it adds (see :func:`metadata_cost`).

        Raises
        ------
        BagError
            If the bag's records would then count for more than :data:`MAX_METADATA_BYTES`.

        """
        if self.metadata + cost > MAX_METADATA_BYTES:
            raise BagError(f'{label}: {what} record at byte {offset}: the metadata records of a '
                           f'bag must hold at most {MAX_METADATA_BYTES} bytes in all (each '
                           f'counted with {RECORD_OVERHEAD} more and {ENTRY_OVERHEAD} more a '
                           f'key), got more')
