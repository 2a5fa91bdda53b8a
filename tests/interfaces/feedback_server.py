"""The labeling app with the stand-in learners of ``feedback_learners.py``, for the browser tests of other feedback.

``python feedback_server.py DATABASE DOMAIN...`` serves it on a free port of 127.0.0.1 and prints
``on http://127.0.0.1:PORT`` first, as ``alignpref serve`` does (which builds today's learner, so it
refuses sessions of weak comparisons and rankings).
"""

from __future__ import annotations

import sys

from feedback_learners import StandInLearners
from waitress import create_server

from alignpref.interfaces.session import Labeling
from alignpref.interfaces.store import Store
from alignpref.interfaces.web import create_app


def main() -> None:
    database, *domains = sys.argv[1:]
    labeling = Labeling(Store(database), allowed_domains=tuple(domains), learners=StandInLearners())
    server = create_server(create_app(labeling, tuple(domains)), host="127.0.0.1", port=0, threads=2)
    print(f"Serving on http://127.0.0.1:{server.getsockname()[1]} from {database}", flush=True)  # type: ignore[union-attr]
    server.run()


if __name__ == "__main__":
    main()
