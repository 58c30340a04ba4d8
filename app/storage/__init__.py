"""How sessions are stored: one JSON file (exchange, export, import, older versions) or a session
folder of one JSON index and one JSON file per recording (the store, written change by change).

- :mod:`app.storage.files`: atomic writes, the size limit every reader applies, the reader of a
  single-file session.
- :mod:`app.storage.folder`: the session folder (index, recording files, lazy arrays, cleanup).
- :mod:`app.storage.exchange`: one file from a folder and back, and splitting a session.

:mod:`app.store` (``SessionStore``) is the front door.
"""
