"""The servers the test command provides are real and isolated (a fresh PostgreSQL database, a Redis DB number)."""

import sqlalchemy as sa


def test_postgres_database_is_our_own(postgres_url):
    """The tests write to a database the fixture created for this run, never to the server's own databases."""
    engine = sa.create_engine(postgres_url)
    with engine.connect() as conn:
        name = conn.execute(sa.text("select current_database()")).scalar()
    engine.dispose()
    assert name.startswith("graspset_test_")


def test_redis_round_trip(redis_url):
    import redis

    r = redis.Redis.from_url(redis_url)
    key = "graspset:test:reachable"
    r.set(key, "1", ex=30)
    assert r.get(key) == b"1"
    r.delete(key)
