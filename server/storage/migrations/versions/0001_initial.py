"""The initial index: maps, jobs, orders, places, zones, VDA 5050 orders, fleet robots, stored
sessions, and which server hosts which robot (``robot_owners``).

Revision ID: 0001
Revises:
Create Date: 2026-12-18
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None

# Frozen copy of server.storage.schema.KEY: a migration never imports the live schema.
KEY = sa.Text().with_variant(sa.Text(collation="C"), "postgresql")


def upgrade() -> None:
    op.create_table(
        "maps",
        sa.Column("id", KEY, primary_key=True),
        sa.Column("name", KEY, nullable=False, unique=True),
        sa.Column("created_at", sa.Float, nullable=False),
        sa.Column("meta", sa.Text, nullable=False),
    )
    op.create_table(
        "jobs",
        sa.Column("id", KEY, primary_key=True),
        sa.Column("created_at", sa.Float, nullable=False),
        sa.Column("status", sa.Text, nullable=False),
        sa.Column("record", sa.Text, nullable=False),
    )
    for name, key in (("orders", "id"), ("vda_orders", "order_id"), ("sessions", "id")):
        op.create_table(
            name,
            sa.Column(key, KEY, primary_key=True),
            sa.Column("created_at", sa.Float, nullable=False),
            sa.Column("record", sa.Text, nullable=False),
        )
    op.create_table(
        "places",
        sa.Column("map_id", KEY, primary_key=True),
        sa.Column("name", KEY, primary_key=True),
        sa.Column("record", sa.Text, nullable=False),
    )
    op.create_table(
        "zones",
        sa.Column("id", KEY, primary_key=True),
        sa.Column("map_id", KEY, nullable=False),
        sa.Column("record", sa.Text, nullable=False),
    )
    op.create_table(
        "fleet_robots",
        sa.Column("robot_id", KEY, primary_key=True),
        sa.Column("record", sa.Text, nullable=False),
    )
    op.create_table(
        "robot_owners",
        sa.Column("robot_id", KEY, primary_key=True),
        sa.Column("server_id", KEY, nullable=False),
        sa.Column("claimed_at", sa.Float, nullable=False),
        sa.Column("lease_until", sa.Float, nullable=False),
    )


def downgrade() -> None:
    for name in ("robot_owners", "fleet_robots", "zones", "places", "sessions", "vda_orders",
                 "orders", "jobs", "maps"):  # fmt: skip
        op.drop_table(name)
