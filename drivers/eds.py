"""The object dictionaries of the bus's nodes, read from their EDS files.

Every node on the bus — a drive, the IMU, their simulated stand-ins — takes its object
dictionary from an EDS file named in the configuration. A file that is missing, unreadable
or not an EDS is a configuration error naming the file, raised where the dictionary is
built, not an ``OSError`` from deep inside canopen.

A file is parsed once per process and node id (every bring-up builds a dictionary per node,
its simulated stand-in one more: 8.5 ms each); each caller gets a copy of its own (0.4 ms),
so no two nodes share a dictionary. The file is read at every call and its bytes are the
key: a file changed on disk is parsed again.
"""

from __future__ import annotations

import configparser
import functools
import io
import os
import pickle

import canopen
from canopen.objectdictionary import ObjectDictionary

from gaits.errors import ConfigError


def object_dictionary(eds_path: str | os.PathLike[str], node_id: int,
                      field: str = "can.eds") -> ObjectDictionary:
    """Node ``node_id``'s object dictionary from the EDS at ``eds_path``.

    Raises:
        ConfigError: the file cannot be read or is not an EDS (``field`` names the setting).
    """
    path = os.fspath(eds_path)
    try:
        with open(path, "rb") as f:
            data = f.read()
        od: ObjectDictionary = pickle.loads(_parsed(path, node_id, data))
        return od
    except OSError as exc:
        raise ConfigError(field, path, f"cannot be read ({exc.strerror})") from None
    except (configparser.Error, UnicodeDecodeError) as exc:
        raise ConfigError(field, path, f"is not an EDS file ({exc})") from None


@functools.lru_cache(maxsize=256)
def _parsed(path: str, node_id: int, data: bytes) -> bytes:
    """The dictionary canopen reads from the file's bytes ``data``, pickled."""
    raw = io.BytesIO(data)
    raw.name = path  # canopen tells the format by the name's suffix
    return pickle.dumps(canopen.import_od(io.TextIOWrapper(raw), node_id))
