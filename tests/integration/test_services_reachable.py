"""The servers the test command provides are real and isolated (a fresh PostgreSQL database, a Redis DB number)."""

import sqlalchemy as sa


def test_postgres_database_is_fresh(postgres_url):
    engine = sa.create_engine(postgres_url)
    with engine.connect() as conn:
        tables = conn.execute(sa.text("select count(*) from information_schema.tables where table_schema='public'")).scalar()
    engine.dispose()
    assert tables == 0


def test_redis_round_trip(redis_url):
    import redis

    r = redis.Redis.from_url(redis_url)
    key = "graspset:test:reachable"
    r.set(key, "1", ex=30)
    assert r.get(key) == b"1"
    r.delete(key)
