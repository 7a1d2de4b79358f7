-- Cairn's state. Complex values are stored as their cairn.v1 protobuf
-- encoding (BLOB columns), so that what a client sent comes back byte for
-- byte; the columns beside them are what queries filter and order by.

CREATE TABLE sites (
    id                TEXT PRIMARY KEY NOT NULL,
    name              TEXT NOT NULL,
    created_at_ms     INTEGER NOT NULL,
    nx                INTEGER NOT NULL,
    ny                INTEGER NOT NULL,
    cell              REAL NOT NULL,
    origin_x          REAL NOT NULL,
    origin_y          REAL NOT NULL,
    robot             BLOB NOT NULL,  -- cairn.v1.RobotModel
    start             BLOB NOT NULL,  -- cairn.v1.Pose2D
    target            BLOB NOT NULL,  -- cairn.v1.TargetArea
    parameters        BLOB NOT NULL,  -- cairn.v1.Parameters, fully resolved
    structure_version INTEGER NOT NULL
) STRICT;

CREATE TABLE structures (
    site_id       TEXT NOT NULL REFERENCES sites(id) ON DELETE CASCADE,
    version       INTEGER NOT NULL,
    cause         INTEGER NOT NULL,
    placement_id  TEXT NOT NULL DEFAULT '',
    created_at_ms INTEGER NOT NULL,
    height_map    BLOB NOT NULL,      -- cairn.v1.HeightMap
    PRIMARY KEY (site_id, version)
) STRICT;

CREATE TABLE stones (
    id            TEXT PRIMARY KEY NOT NULL,
    site_id       TEXT NOT NULL REFERENCES sites(id) ON DELETE CASCADE,
    created_at_ms INTEGER NOT NULL,
    volume        REAL NOT NULL,
    mass          REAL NOT NULL,
    placed        INTEGER NOT NULL DEFAULT 0,
    stone         BLOB NOT NULL       -- cairn.v1.Stone, with meshes
) STRICT;
CREATE INDEX stones_by_site ON stones(site_id, id);

CREATE TABLE plans (
    id                TEXT PRIMARY KEY NOT NULL,
    site_id           TEXT NOT NULL REFERENCES sites(id) ON DELETE CASCADE,
    structure_version INTEGER NOT NULL,
    stone_id          TEXT NOT NULL,
    created_at_ms     INTEGER NOT NULL,
    request           BLOB NOT NULL,  -- cairn.v1.PlanDepositionRequest
    plan              BLOB NOT NULL   -- cairn.v1.DepositionPlan
) STRICT;
CREATE INDEX plans_by_site ON plans(site_id, id);

CREATE TABLE placements (
    id                TEXT PRIMARY KEY NOT NULL,
    site_id           TEXT NOT NULL REFERENCES sites(id) ON DELETE CASCADE,
    sequence          INTEGER NOT NULL,
    stone_id          TEXT NOT NULL,
    outcome           INTEGER NOT NULL,
    request_id        TEXT,
    structure_version INTEGER NOT NULL,
    created_at_ms     INTEGER NOT NULL,
    report            BLOB NOT NULL,  -- cairn.v1.PlacementReport
    UNIQUE (site_id, sequence),
    UNIQUE (site_id, request_id)
) STRICT;
