"""Closing a session (:class:`labrig.session.SessionWriter`'s close path, kept apart from the recording path
in ``writer.py``): end SWMR, reopen the file for the final attributes (status last), fsync, then remove
the journal and the lock — or keep the journal when the close did not fully succeed."""
from __future__ import annotations

from concurrent.futures import Future

from labrig.errors import DiskFullError, SessionError

from .files import _disk_full, _fsync_dir, _fsync_path, _in_thread, _is_enospc, _one_line, _open_retry, _tolerant
from .format import STATUSES, _finalize, journal_path, lock_path


class _Closing:
    """The close path of :class:`labrig.session.SessionWriter` (a mixin: it uses the writer's state —
    ``_lock``, ``_timer``, ``_file``, ``journal``, ``_n``, the deferred attributes — and ``_write_pending``,
    ``_finish_syncing``)."""

    def close(self, status: str = "complete", reason: str = "") -> None:
        """Finish the session: end SWMR, write final status/attrs/truth, delete journal and lock.

        After a :class:`DiskFullError` the close is best effort: the file is given status
        ``failed`` if possible and the journal is kept for :func:`recover`.
        """
        if status not in STATUSES or status == "recording":
            raise SessionError(f"close status must be complete, interrupted or failed, got {status!r}")
        self._timer.stop()  # (outside the lock: a tick may be waiting for it)
        with self._lock:
            if self._closed:
                return
            self._closed = True
            error: Exception | None = self._unreported
            was_broken = self._broken is not None and error is None
            ok = False
            try:
                self._finish_syncing()
            except SessionError as exc:  # a background fsync failed and nobody has been told yet
                if isinstance(exc, DiskFullError):
                    self._broken = exc
                error = exc
            if self._broken is not None or error is not None:
                status, reason = "failed", str(self._broken or error)
            tolerant = was_broken or error is not None
            try:
                data_synced = self._end_swmr(tolerant=tolerant)
                try:
                    with _open_retry(self.path, "r+") as f:
                        in_file = int(min(ds.shape[0] for ds in f["channels"].values()))
                        if in_file < self._n:  # HDF5 lost the last samples (a full disk); the journal has them
                            status, reason = "failed", (f"{reason}; only {in_file} of {self._n} samples reached the "
                                                        f"file: run `labrig recover {self.path}`")
                        _finalize(f, status=status, reason=reason, n_samples=in_file, extra_attrs=self._extra_attrs,
                                  devices=self._devices, truth=self._truth, truth_attrs=self._truth_attrs,
                                  gap_reasons=self._gap_reasons)
                    self.final_status, self.samples_in_file = status, in_file
                finally:
                    _tolerant(tolerant, data_synced.result)
                _tolerant(tolerant, lambda: _fsync_path(self.path))
                ok = not tolerant and in_file == self._n
            except (OSError, RuntimeError, SessionError) as exc:
                if error is None:  # (otherwise the first error is the one to report)
                    if isinstance(exc, DiskFullError):
                        error = exc
                    else:
                        error = _disk_full(self.path, "the final status") if _is_enospc(exc) else SessionError(
                            f"cannot close session {self.path} ({_one_line(exc)}): run `labrig recover {self.path}`")
                        error.__cause__ = exc
            finally:
                if self._file is not None:
                    try:
                        self._file.close()
                    except Exception:  # noqa: BLE001 - best effort on a failing disk
                        pass
                    self._file = None
            self._release(keep_journal=not ok)
            if error is not None and not was_broken:
                raise error

    def outcome(self) -> str:
        """What :meth:`close` left, to finish a message: "was closed with the N samples recorded before",
        or that the file was left unclosed and its journal keeps them."""
        if self.final_status is None:
            return f"was left unclosed: its journal keeps the {self._n} samples recorded before"
        if self.samples_in_file is not None and self.samples_in_file < self._n:
            return (f"was closed with {self.samples_in_file} of the {self._n} samples recorded before "
                    f"(the journal keeps all {self._n})")
        return f"was closed with the {self._n} samples recorded before"

    def _end_swmr(self, tolerant: bool) -> Future:
        """Write what is buffered, close the SWMR file and get the journal to disk; returns the running
        fsync of the file's data (it overlaps the final attributes). The journal must be on disk before
        the file is reopened for them (a power loss there could spoil the file); its fsync overlaps the
        HDF5 flush. ``tolerant``: see :func:`_tolerant`."""
        self._write_pending()
        journal_synced = None if self.journal is None else _in_thread(self.journal.sync, "labrig-journal-fsync")
        closed = False
        try:
            self._file.flush()
            self._file.close()
            self._file = None
            closed = True
        finally:  # the journal's fsync never outlives the close (its descriptor is closed next)
            if journal_synced is not None:
                _tolerant(tolerant or not closed, journal_synced.result)
        return _in_thread(lambda: _fsync_path(self.path), "labrig-h5-fsync")

    def _release(self, keep_journal: bool) -> None:
        try:
            self._finish_syncing()  # nothing may fsync a closed descriptor
        except Exception:  # noqa: BLE001 - an error of a failed close was raised already
            pass
        if self.journal is not None:
            self.journal.close()
            if not keep_journal:
                try:
                    journal_path(self.path).unlink()
                except OSError:
                    pass
        try:
            lock_path(self.path).unlink()
        except OSError:
            pass
        _fsync_dir(self.path)
