#include "cuffwatch/store/user_repository.hpp"

namespace cuffwatch::store {
namespace {

constexpr const char* kUserColumns = "id, username, display_name, role, password_hash, disabled, created_at, updated_at";

UserRecord read_user(const Statement& s) {
  UserRecord u;
  u.id = s.int64(0);
  u.username = s.text(1);
  u.display_name = s.text(2);
  u.role = s.text(3);
  u.password_hash = s.text(4);
  u.disabled = s.int64(5) != 0;
  u.created_at = s.text(6);
  u.updated_at = s.text(7);
  return u;
}

constexpr const char* kTokenColumns = "id, token_hash, kind, user_id, role, name, created_at, expires_at, revoked_at";

TokenRecord read_token(const Statement& s) {
  TokenRecord t;
  t.id = s.int64(0);
  t.token_hash = s.text(1);
  t.kind = s.text(2);
  t.user_id = s.int64(3);
  t.role = s.text(4);
  t.name = s.text(5);
  t.created_at = s.text(6);
  t.expires_at = s.optional_text(7);
  t.revoked_at = s.optional_text(8);
  return t;
}

}  // namespace

Id UserRepository::insert(const UserRecord& u) {
  try {
    c_.prepare("INSERT INTO users (username, display_name, role, password_hash, disabled, created_at, updated_at) "
               "VALUES (?, ?, ?, ?, ?, ?, ?)")
        ->bind(1, u.username)
        .bind(2, u.display_name)
        .bind(3, u.role)
        .bind(4, u.password_hash)
        .bind(5, u.disabled)
        .bind(6, u.created_at)
        .bind(7, u.updated_at)
        .run();
  } catch (const DatabaseError& e) {
    if (e.is_unique_violation()) throw common::conflict("username '" + u.username + "' is taken", "username");
    throw;
  }
  return c_.last_insert_id();
}

void UserRepository::update(const UserRecord& u) {
  c_.prepare("UPDATE users SET display_name = ?, role = ?, password_hash = ?, disabled = ?, updated_at = ? WHERE id = ?")
      ->bind(1, u.display_name)
      .bind(2, u.role)
      .bind(3, u.password_hash)
      .bind(4, u.disabled)
      .bind(5, u.updated_at)
      .bind(6, u.id)
      .run();
}

std::optional<UserRecord> UserRepository::find(Id id) {
  auto q = c_.prepare(std::string("SELECT ") + kUserColumns + " FROM users WHERE id = ?");
  q->bind(1, id);
  if (!q->step()) return std::nullopt;
  return read_user(*q);
}

std::optional<UserRecord> UserRepository::find_by_username(const std::string& username) {
  auto q = c_.prepare(std::string("SELECT ") + kUserColumns + " FROM users WHERE username = ?");
  q->bind(1, username);
  if (!q->step()) return std::nullopt;
  return read_user(*q);
}

Page<UserRecord> UserRepository::list(const Filter& f, const std::optional<Keyset>& after, int limit) {
  auto q = c_.prepare(std::string("SELECT ") + kUserColumns +
                      " FROM users WHERE (?1 IS NULL OR role = ?1) AND (?2 IS NULL OR disabled = ?2)"
                      " AND (?3 IS NULL OR username > ?3) ORDER BY username LIMIT ?4");
  q->bind(1, f.role);
  if (f.disabled) q->bind(2, *f.disabled);
  if (after) q->bind(3, after->key);
  q->bind(4, limit + 1);
  std::vector<UserRecord> rows;
  while (q->step()) rows.push_back(read_user(*q));
  return make_page(std::move(rows), limit, [](const UserRecord& u) { return u.username; });
}

std::int64_t UserRepository::count() {
  auto q = c_.prepare("SELECT COUNT(*) FROM users");
  q->step();
  return q->int64(0);
}

Id TokenRepository::insert(const TokenRecord& t) {
  c_.prepare("INSERT INTO tokens (token_hash, kind, user_id, role, name, created_at, expires_at, revoked_at) "
             "VALUES (?, ?, ?, ?, ?, ?, ?, ?)")
      ->bind(1, t.token_hash)
      .bind(2, t.kind)
      .bind(3, t.user_id)
      .bind(4, t.role)
      .bind(5, t.name)
      .bind(6, t.created_at)
      .bind(7, t.expires_at)
      .bind(8, t.revoked_at)
      .run();
  return c_.last_insert_id();
}

std::optional<TokenRecord> TokenRepository::find_by_hash(const std::string& token_hash) {
  auto q = c_.prepare(std::string("SELECT ") + kTokenColumns + " FROM tokens WHERE token_hash = ?");
  q->bind(1, token_hash);
  if (!q->step()) return std::nullopt;
  return read_token(*q);
}

std::optional<TokenRecord> TokenRepository::find(Id id) {
  auto q = c_.prepare(std::string("SELECT ") + kTokenColumns + " FROM tokens WHERE id = ?");
  q->bind(1, id);
  if (!q->step()) return std::nullopt;
  return read_token(*q);
}

void TokenRepository::revoke(Id id, const std::string& at) {
  c_.prepare("UPDATE tokens SET revoked_at = ? WHERE id = ? AND revoked_at IS NULL")->bind(1, at).bind(2, id).run();
}

void TokenRepository::revoke_all_for_user(Id user_id, const std::string& at, std::optional<std::string> kind,
                                          std::optional<Id> keep) {
  c_.prepare("UPDATE tokens SET revoked_at = ?1 WHERE user_id = ?2 AND revoked_at IS NULL"
             " AND (?3 IS NULL OR kind = ?3) AND (?4 IS NULL OR id <> ?4)")
      ->bind(1, at)
      .bind(2, user_id)
      .bind(3, kind)
      .bind(4, keep)
      .run();
}

Page<TokenRecord> TokenRepository::list_service(std::optional<Id> user_id, const std::optional<Keyset>& after, int limit) {
  auto q = c_.prepare(std::string("SELECT ") + kTokenColumns +
                      " FROM tokens WHERE kind = 'service' AND (?1 IS NULL OR user_id = ?1)"
                      " AND (?2 IS NULL OR id < ?2) ORDER BY id DESC LIMIT ?3");
  q->bind(1, user_id);
  if (after) q->bind(2, after->id);
  q->bind(3, limit + 1);
  std::vector<TokenRecord> rows;
  while (q->step()) rows.push_back(read_token(*q));
  return make_page(std::move(rows), limit, [](const TokenRecord&) { return std::string(); });
}

}  // namespace cuffwatch::store
