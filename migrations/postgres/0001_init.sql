-- Cairn's state on PostgreSQL: the same tables as migrations/sqlite, with
-- PostgreSQL's types (BIGINT, DOUBLE PRECISION, BYTEA). Complex values are
-- stored as their cairn.v1 protobuf encoding; the columns beside them are
-- what queries filter and order by.

CREATE TABLE sites (
    id                TEXT PRIMARY KEY NOT NULL,
    name              TEXT NOT NULL,
    created_at_ms     BIGINT NOT NULL,
    nx                BIGINT NOT NULL,
    ny                BIGINT NOT NULL,
    cell              DOUBLE PRECISION NOT NULL,
    origin_x          DOUBLE PRECISION NOT NULL,
    origin_y          DOUBLE PRECISION NOT NULL,
    robot             BYTEA NOT NULL,  -- cairn.v1.RobotModel
    start             BYTEA NOT NULL,  -- cairn.v1.Pose2D
    target            BYTEA NOT NULL,  -- cairn.v1.TargetArea
    parameters        BYTEA NOT NULL,  -- cairn.v1.Parameters, fully resolved
    structure_version BIGINT NOT NULL
);

CREATE TABLE structures (
    site_id       TEXT NOT NULL REFERENCES sites(id) ON DELETE CASCADE,
    version       BIGINT NOT NULL,
    cause         BIGINT NOT NULL,
    placement_id  TEXT NOT NULL DEFAULT '',
    created_at_ms BIGINT NOT NULL,
    height_map    BYTEA NOT NULL,      -- cairn.v1.HeightMap
    PRIMARY KEY (site_id, version)
);

CREATE TABLE stones (
    id            TEXT PRIMARY KEY NOT NULL,
    site_id       TEXT NOT NULL REFERENCES sites(id) ON DELETE CASCADE,
    created_at_ms BIGINT NOT NULL,
    volume        DOUBLE PRECISION NOT NULL,
    mass          DOUBLE PRECISION NOT NULL,
    placed        BIGINT NOT NULL DEFAULT 0,
    stone         BYTEA NOT NULL       -- cairn.v1.Stone, with meshes
);
CREATE INDEX stones_by_site ON stones(site_id, id);

CREATE TABLE plans (
    id                TEXT PRIMARY KEY NOT NULL,
    site_id           TEXT NOT NULL REFERENCES sites(id) ON DELETE CASCADE,
    structure_version BIGINT NOT NULL,
    stone_id          TEXT NOT NULL,
    created_at_ms     BIGINT NOT NULL,
    request           BYTEA NOT NULL,  -- cairn.v1.PlanDepositionRequest
    plan              BYTEA NOT NULL   -- cairn.v1.DepositionPlan
);
CREATE INDEX plans_by_site ON plans(site_id, id);

CREATE TABLE placements (
    id                TEXT PRIMARY KEY NOT NULL,
    site_id           TEXT NOT NULL REFERENCES sites(id) ON DELETE CASCADE,
    sequence          BIGINT NOT NULL,
    stone_id          TEXT NOT NULL,
    outcome           BIGINT NOT NULL,
    request_id        TEXT,
    structure_version BIGINT NOT NULL,
    created_at_ms     BIGINT NOT NULL,
    report            BYTEA NOT NULL,  -- cairn.v1.PlacementReport
    UNIQUE (site_id, sequence),
    UNIQUE (site_id, request_id)
);
