"""What ``scripts/sweep.py`` and ``scripts/benchmarks/reproduce_thesis.py`` share: Optuna, imported with a
message where the sweep extra is missing, and the storages a study lives in (a journal file that processes on
one machine share, or an SQLAlchemy URL such as ``postgresql://user@host/db`` that any number of machines
join). Not a script itself."""

from __future__ import annotations

from pathlib import Path

#: the PostgreSQL advisory lock under which a process creates Optuna's tables: any fixed key, the same everywhere
TABLES_LOCK_KEY = int.from_bytes(b"sweep.py", "big")


def optuna_module():
    try:
        import optuna
    except ImportError:
        raise SystemExit('error: sweeps need Optuna, an optional extra of this project: pip install -e ".[sweep]"') from None
    return optuna


def open_storage(url_or_path: str):
    """An SQLAlchemy URL as Optuna's RDBStorage, anything else as a journal file that processes share through a
    lock. A plain postgresql:// URL gets the driver of the sweep extra, psycopg 3 (SQLAlchemy < 2.1 would pick
    psycopg2). A journal file that cannot be written, or a server that cannot be reached, stops with one line that
    says which and what to check."""
    optuna = optuna_module()
    if "://" not in url_or_path:
        try:
            Path(url_or_path).parent.mkdir(parents=True, exist_ok=True)
            open(url_or_path, "ab").close()  # now, not at the study's first write, deep inside Optuna
        except OSError as error:
            raise SystemExit(f"error: cannot write the journal file {url_or_path}: {why_not_written(error)}") from None
        return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(url_or_path))
    import sqlalchemy

    url = url_or_path
    if url.startswith("postgresql://"):
        url = "postgresql+psycopg://" + url[len("postgresql://") :]
    try:
        if url.startswith("postgresql"):
            return rdb_storage_under_lock(url)
        return optuna.storages.RDBStorage(url)
    except sqlalchemy.exc.OperationalError as error:
        reason = "; ".join(" ".join(line.split()) for line in str(error.orig or error).splitlines() if line.strip())
        raise SystemExit(
            f"error: cannot open the storage {shown(url_or_path)}: {reason} (check the URL's host, port, database, "
            "user and password, and that the server is running)"
        ) from None


def why_not_written(error: OSError) -> str:
    """An OSError of making or writing a path, in words: a folder on the way that is a file is named as such (mkdir
    says "File exists" of it, open says "Not a directory")."""
    if isinstance(error, (FileExistsError, NotADirectoryError)):
        blocking = next((parent for parent in Path(error.filename).parents if parent.is_file()), Path(error.filename))
        return f"{blocking} is not a folder"
    return error.strerror


def rdb_storage_under_lock(url: str):
    """Optuna's RDBStorage on PostgreSQL, built while this process holds an advisory lock: building it creates the
    tables that are missing, and two processes creating them at once on a fresh database collide (UniqueViolation
    on CREATE TYPE studydirection). The lock is held by a transaction on a connection of its own, whose end
    releases it."""
    import sqlalchemy

    optuna = optuna_module()
    lock_engine = sqlalchemy.create_engine(url, poolclass=sqlalchemy.pool.NullPool)
    try:
        with lock_engine.begin() as connection:
            connection.execute(sqlalchemy.text("SELECT pg_advisory_xact_lock(:key)"), {"key": TABLES_LOCK_KEY})
            return optuna.storages.RDBStorage(url)
    finally:
        lock_engine.dispose()


def shown(storage: str) -> str:
    """The storage as messages show it: a URL without its password."""
    if "://" not in storage:
        return storage
    import sqlalchemy

    return sqlalchemy.engine.make_url(storage).render_as_string(hide_password=True)
