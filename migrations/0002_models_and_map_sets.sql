-- Musculoskeletal models (shipped and uploaded), the strain-map sets built from them, and each patient's
-- strain settings. Files live under the data dir; rows name them by a path relative to it.

-- One row per distinct file: sha256 is of the file's bytes, so uploading the same file again finds this row.
-- summary is a JSON object (bodies, coordinates, muscles, which rotator-cuff elements, OpenSim version).
CREATE TABLE models (
  id          INTEGER PRIMARY KEY,
  name        TEXT NOT NULL,
  kind        TEXT NOT NULL CHECK (kind IN ('builtin', 'uploaded')),
  format      TEXT NOT NULL CHECK (format IN ('osim', 'cwmodel')),
  sha256      TEXT NOT NULL UNIQUE CHECK (length(sha256) = 64 AND sha256 NOT GLOB '*[^0-9a-f]*'),
  file_name   TEXT NOT NULL,
  stored_path TEXT NOT NULL,
  size_bytes  INTEGER NOT NULL CHECK (size_bytes > 0),
  licence     TEXT NOT NULL,
  attribution TEXT NOT NULL,
  summary     TEXT NOT NULL DEFAULT '{}',
  uploaded_by INTEGER REFERENCES users(id),
  created_at  TEXT NOT NULL,
  archived    INTEGER NOT NULL DEFAULT 0 CHECK (archived IN (0, 1)),
  CHECK ((kind = 'builtin') = (uploaded_by IS NULL))
);
CREATE INDEX models_by_created ON models(created_at, id);

-- A set of strain maps of one model. cache_key identifies what was asked for (model hash + spec), so the same
-- request finds the set already built (or being built). spec is a JSON object (elements, aggregate, grid,
-- activation levels). directory holds the map files, relative to the data dir.
CREATE TABLE map_sets (
  id          INTEGER PRIMARY KEY,
  model_id    INTEGER NOT NULL REFERENCES models(id),
  cache_key   TEXT NOT NULL UNIQUE CHECK (length(cache_key) = 64 AND cache_key NOT GLOB '*[^0-9a-f]*'),
  kind        TEXT NOT NULL CHECK (kind IN ('passive', 'active')),
  spec        TEXT NOT NULL DEFAULT '{}',
  status      TEXT NOT NULL CHECK (status IN ('queued', 'building', 'ready', 'failed', 'cancelled', 'interrupted')),
  error       TEXT,
  created_by  INTEGER REFERENCES users(id),
  created_at  TEXT NOT NULL,
  started_at  TEXT,
  finished_at TEXT,
  directory   TEXT NOT NULL
);
CREATE INDEX map_sets_by_created ON map_sets(created_at, id);
CREATE INDEX map_sets_by_model ON map_sets(model_id);
CREATE INDEX map_sets_by_status ON map_sets(status);

-- At most one row per patient; no row means the defaults. model_id NULL means the default model.
-- thresholds: {"supraspinatus": {"unsafe": 2, "damped": 1.5}, ...} in strain %; multipliers: {"supraspinatus": 1, ...}.
CREATE TABLE patient_strain_settings (
  patient_id  INTEGER PRIMARY KEY REFERENCES patients(id),
  model_id    INTEGER REFERENCES models(id),
  thresholds  TEXT NOT NULL,
  multipliers TEXT NOT NULL,
  updated_at  TEXT NOT NULL,
  version     INTEGER NOT NULL DEFAULT 1
);
