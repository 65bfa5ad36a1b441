-- Accounts, tokens, patients, therapy sessions and the append-only audit log.
-- Times are ISO-8601 UTC text with milliseconds ('2026-12-13T11:22:33.456Z'): they sort as they read.

CREATE TABLE users (
  id            INTEGER PRIMARY KEY,
  username      TEXT NOT NULL UNIQUE,
  display_name  TEXT NOT NULL DEFAULT '',
  role          TEXT NOT NULL CHECK (role IN ('admin', 'clinician', 'teleoperator', 'device')),
  password_hash TEXT NOT NULL,
  disabled      INTEGER NOT NULL DEFAULT 0 CHECK (disabled IN (0, 1)),
  created_at    TEXT NOT NULL,
  updated_at    TEXT NOT NULL
);

-- Bearer tokens: only a hash of the secret is kept. kind 'session' (login) or 'service' (integrators).
CREATE TABLE tokens (
  id          INTEGER PRIMARY KEY,
  token_hash  TEXT NOT NULL UNIQUE,
  kind        TEXT NOT NULL CHECK (kind IN ('session', 'service')),
  user_id     INTEGER NOT NULL REFERENCES users(id),
  role        TEXT NOT NULL CHECK (role IN ('admin', 'clinician', 'teleoperator', 'device')),
  name        TEXT NOT NULL DEFAULT '',
  created_at  TEXT NOT NULL,
  expires_at  TEXT,
  revoked_at  TEXT
);
CREATE INDEX tokens_by_user ON tokens(user_id, kind);

CREATE TABLE patients (
  id                  INTEGER PRIMARY KEY,
  pseudonym           TEXT NOT NULL UNIQUE,
  name                TEXT NOT NULL,
  name_folded         TEXT NOT NULL,      -- lower-cased name for search and sorting
  date_of_birth       TEXT NOT NULL,
  sex                 TEXT NOT NULL CHECK (sex IN ('female', 'male', 'other', 'unknown')),
  affected_side       TEXT NOT NULL CHECK (affected_side IN ('left', 'right', 'both')),
  diagnosis_tendon    TEXT NOT NULL DEFAULT 'none',
  diagnosis_condition TEXT NOT NULL DEFAULT 'intact',
  surgery_date        TEXT,
  notes               TEXT NOT NULL DEFAULT '',
  archived            INTEGER NOT NULL DEFAULT 0 CHECK (archived IN (0, 1)),
  created_at          TEXT NOT NULL,
  updated_at          TEXT NOT NULL,
  version             INTEGER NOT NULL DEFAULT 1
);
CREATE INDEX patients_by_archived_pseudonym ON patients(archived, pseudonym);
CREATE INDEX patients_by_name ON patients(name_folded, id);
CREATE INDEX patients_by_created ON patients(created_at, id);

CREATE TABLE patient_clinicians (
  patient_id   INTEGER NOT NULL REFERENCES patients(id),
  clinician_id INTEGER NOT NULL REFERENCES users(id),
  PRIMARY KEY (patient_id, clinician_id)
) WITHOUT ROWID;
CREATE INDEX patient_clinicians_by_clinician ON patient_clinicians(clinician_id, patient_id);

CREATE TABLE therapy_sessions (
  id              INTEGER PRIMARY KEY,
  patient_id      INTEGER NOT NULL REFERENCES patients(id),
  clinician_id    INTEGER REFERENCES users(id),
  teleoperator_id INTEGER REFERENCES users(id),
  status          TEXT NOT NULL CHECK (status IN ('planned', 'started', 'finished', 'aborted')),
  protocol        TEXT NOT NULL,
  notes           TEXT NOT NULL DEFAULT '',
  scheduled_at    TEXT,
  started_at      TEXT,
  finished_at     TEXT,
  archived        INTEGER NOT NULL DEFAULT 0 CHECK (archived IN (0, 1)),
  created_at      TEXT NOT NULL,
  updated_at      TEXT NOT NULL,
  version         INTEGER NOT NULL DEFAULT 1
);
CREATE INDEX sessions_by_patient ON therapy_sessions(patient_id, created_at);
CREATE INDEX sessions_by_created ON therapy_sessions(created_at, id);
CREATE INDEX sessions_by_teleoperator ON therapy_sessions(teleoperator_id);

-- Who did what to which record. target_ref is the patient's pseudonym (never personal data);
-- changes is a JSON object {field: {"from": .., "to": ..}} with personal fields reduced to {"changed": true}.
CREATE TABLE audit_log (
  id          INTEGER PRIMARY KEY,
  at          TEXT NOT NULL,
  actor_id    INTEGER REFERENCES users(id),
  action      TEXT NOT NULL,
  target_type TEXT NOT NULL,
  target_id   INTEGER,
  target_ref  TEXT NOT NULL DEFAULT '',
  changes     TEXT NOT NULL DEFAULT '{}'
);
CREATE INDEX audit_by_target ON audit_log(target_type, target_id);
CREATE INDEX audit_by_actor ON audit_log(actor_id);

CREATE TRIGGER audit_log_no_update BEFORE UPDATE ON audit_log
BEGIN SELECT RAISE(ABORT, 'audit_log is append-only'); END;
CREATE TRIGGER audit_log_no_delete BEFORE DELETE ON audit_log
BEGIN SELECT RAISE(ABORT, 'audit_log is append-only'); END;
