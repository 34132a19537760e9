"""Alembic environment: migrations of the job records (SQLite and PostgreSQL).

Run through :func:`app.db.migrate`, which passes an open connection.
"""

from alembic import context

from app.db import metadata

config = context.config
target_metadata = metadata


def run_migrations() -> None:
    conn = config.attributes.get("connection")
    if conn is None:  # `alembic` on the command line: connect to sqlalchemy.url
        import sqlalchemy as sa

        engine = sa.create_engine(str(config.get_main_option("sqlalchemy.url")))
        with engine.begin() as conn:
            context.configure(connection=conn, target_metadata=target_metadata, render_as_batch=True)
            with context.begin_transaction():
                context.run_migrations()
        return
    context.configure(connection=conn, target_metadata=target_metadata, render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()


run_migrations()
