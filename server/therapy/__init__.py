"""The engine half of server/: the paper's Algorithm 1 composed from control/ and policy/.

``algorithm`` is the therapy loop (Algorithm 1), ``bridge`` converts between control's records
and policy's arrays, ``figures`` draws one episode, and ``study`` is the headless experiment
(protocol, scheduling, results, claims, figures). Nothing here imports FastAPI, SQLAlchemy,
viser or the service half of server/ (enforced by tests/test_architecture.py): a study runs
without the web stack. server/ is the only package that imports both control/ and policy/.
"""
