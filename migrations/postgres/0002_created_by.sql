-- Who wrote each row (issue 15): the bearer token's name, or the
-- unverified x-cairn-client metadata on a server without --auth-tokens;
-- empty for rows written before this migration.
ALTER TABLE sites ADD COLUMN created_by TEXT NOT NULL DEFAULT '';
ALTER TABLE structures ADD COLUMN created_by TEXT NOT NULL DEFAULT '';
ALTER TABLE stones ADD COLUMN created_by TEXT NOT NULL DEFAULT '';
ALTER TABLE plans ADD COLUMN created_by TEXT NOT NULL DEFAULT '';
ALTER TABLE placements ADD COLUMN created_by TEXT NOT NULL DEFAULT '';
