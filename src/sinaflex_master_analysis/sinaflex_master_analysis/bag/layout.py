"""
Where a bag's messages are: a rosbag2 folder (metadata.yaml), a single .mcap, or a .db3.

``resolve_bag`` checks the layout before anything is read and raises BagError with one line
for what rosbag2 itself would refuse: a metadata.yaml that is not a rosbag2 information
mapping (a list, not UTF-8, a directory), files it names that are missing or outside the
folder, a storage identifier that does not match the files, a .db3 without its metadata.
"""

import os

import yaml

from sinaflex_master_analysis.bag.mcap_read import MAGIC, BagError

STORAGE_EXTENSIONS = {'mcap': '.mcap', 'sqlite3': '.db3'}
SQLITE_MAGIC = b'SQLite format 3\x00'
MAX_METADATA_BYTES = 64 << 20


def _magic(path, n=16):
    try:
        with open(path, 'rb') as f:
            return f.read(n)
    except OSError:
        return b''


def _kind_of(path):
    head = _magic(path)
    if head.startswith(MAGIC):
        return 'mcap'
    if head.startswith(SQLITE_MAGIC):
        return 'sqlite3'
    return None


def read_metadata(meta_path):
    """Return the ``rosbag2_bagfile_information`` mapping of a metadata.yaml (BagError if not)."""
    if os.path.isdir(meta_path):
        raise BagError(f'{meta_path}: a directory, not a rosbag2 metadata file')
    try:
        if os.path.getsize(meta_path) > MAX_METADATA_BYTES:
            raise BagError(f'{meta_path}: over {MAX_METADATA_BYTES >> 20} MiB, not a rosbag2 '
                           f'metadata file')
        with open(meta_path, 'rb') as f:
            text = f.read().decode('utf-8')
    except UnicodeDecodeError:
        raise BagError(f'{meta_path}: not UTF-8 text, not a rosbag2 metadata file') from None
    except OSError as exc:
        raise BagError(f'{meta_path}: {exc.strerror}') from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, 'problem_mark', None), 'line', None)
        where = f' (line {line + 1})' if line is not None else ''
        raise BagError(f'{meta_path}: not valid YAML{where}') from None
    info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        found = type(doc).__name__ if not isinstance(doc, dict) else 'a mapping without it'
        raise BagError(f'{meta_path}: no rosbag2_bagfile_information mapping (found '
                       f'{found})')
    return info


def _listed_files(folder, meta_path, info):
    paths = info.get('relative_file_paths')
    if not isinstance(paths, list) or not paths or \
            not all(isinstance(p, str) and p for p in paths):
        raise BagError(f'{meta_path}: relative_file_paths must be a non-empty list of file '
                       f'names')
    root = os.path.realpath(folder)
    files, missing = [], []
    for rel in paths:
        full = os.path.realpath(os.path.join(folder, rel))
        if os.path.isabs(rel) or not full.startswith(root + os.sep):
            raise BagError(f'{meta_path}: {rel!r} is outside the bag folder')
        if not os.path.isfile(full):
            missing.append(rel)
        files.append(full)
    if missing:
        raise BagError(f'{folder}: metadata.yaml names {len(missing)} missing file(s): '
                       f'{", ".join(missing[:5])}{" ..." if len(missing) > 5 else ""}')
    return files


def resolve_bag(path):
    """
    Resolve a bag path to (storage, files, metadata or None).

    ``storage`` is 'mcap' or 'sqlite3'; ``files`` are every file of the bag in order (all of
    them are read); ``metadata`` is the rosbag2 information mapping when there is one.
    """
    if not os.path.lexists(path):
        raise BagError(f'{path}: no such file or directory')
    if os.path.basename(path) == 'metadata.yaml' and os.path.isfile(path):
        path = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        meta_path = os.path.join(path, 'metadata.yaml')
        if not os.path.lexists(meta_path):
            mcaps = sorted(f for f in os.listdir(path) if f.endswith('.mcap')
                           and os.path.isfile(os.path.join(path, f)))
            if mcaps:
                return 'mcap', [os.path.join(path, f) for f in mcaps], None
            if any(f.endswith('.db3') for f in os.listdir(path)):
                raise BagError(f'{path}: .db3 files without metadata.yaml (rosbag2 needs it; '
                               f'`ros2 bag reindex {path}` recreates it)')
            raise BagError(f'{path}: a folder without metadata.yaml or .mcap files')
        info = read_metadata(meta_path)
        if info.get('compression_mode') == 'file' or \
                str(info.get('compression_mode', '')).upper() == 'FILE':
            raise BagError(f'{meta_path}: file-compressed bags are not supported (run `ros2 '
                           f'bag decompress` first)')
        storage = info.get('storage_identifier')
        if storage not in STORAGE_EXTENSIONS:
            raise BagError(f'{meta_path}: storage_identifier {storage!r} is not supported '
                           f'(mcap or sqlite3)')
        files = _listed_files(path, meta_path, info)
        for f in files:
            kind = _kind_of(f)
            if kind != storage:
                what = f'a {kind} file' if kind else 'neither MCAP nor sqlite3'
                raise BagError(f'{meta_path}: storage_identifier is {storage!r} but '
                               f'{os.path.basename(f)} is {what}')
        return storage, files, info
    if not os.path.isfile(path):
        raise BagError(f'{path}: not a regular file or a folder')
    if path.endswith('.db3') or _kind_of(path) == 'sqlite3':
        folder = os.path.dirname(os.path.abspath(path))
        meta_path = os.path.join(folder, 'metadata.yaml')
        if not os.path.isfile(meta_path):
            raise BagError(f'{path}: a .db3 without metadata.yaml beside it (rosbag2 needs '
                           f'it; `ros2 bag reindex {folder}` recreates it)')
        storage, files, info = resolve_bag(folder)
        if os.path.realpath(path) not in files:
            raise BagError(f'{path}: not one of the files its metadata.yaml names')
        return storage, files, info
    return 'mcap', [path], None
