"""People answer the queries: terminal and browser labeling with durable, resumable sessions.

- :mod:`alignpref.interfaces.store`: the database (SQLite by default, any SQLAlchemy URL), its schema upgraded by the
  Alembic revisions of :mod:`alignpref.interfaces.migrations` when it is opened.
- :mod:`alignpref.interfaces.session`: rebuilds a session's learner by replay and decides the next query.
- :mod:`alignpref.interfaces.render`: how a query looks (text side by side, feature table, trajectory plot).
- :mod:`alignpref.interfaces.terminal` and :mod:`alignpref.interfaces.web`: the two front ends (the web app an
  annotator blueprint and an operator blueprint).
- :mod:`alignpref.interfaces.cli`: the ``alignpref label`` and ``alignpref serve`` commands.
- :mod:`alignpref.interfaces.parsing` and :mod:`alignpref.interfaces.limits`: the strict reading of numbers sent as
  text, and the bounds on what a request, an annotator or the operator may ask.
"""
