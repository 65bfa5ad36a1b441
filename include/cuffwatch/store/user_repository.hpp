// Accounts and their bearer tokens (only hashes of token secrets are stored).
#pragma once

#include "cuffwatch/store/database.hpp"
#include "cuffwatch/store/records.hpp"

namespace cuffwatch::store {

class UserRepository {
 public:
  explicit UserRepository(Connection& c) : c_(c) {}

  // Throws common::Error{conflict} when the username is taken.
  Id insert(const UserRecord& u);
  void update(const UserRecord& u);   // display_name, role, password_hash, disabled, updated_at
  std::optional<UserRecord> find(Id id);
  std::optional<UserRecord> find_by_username(const std::string& username);
  struct Filter {
    std::optional<std::string> role;
    std::optional<bool> disabled;
  };
  Page<UserRecord> list(const Filter& f, const std::optional<Keyset>& after, int limit);
  std::int64_t count();

 private:
  Connection& c_;
};

class TokenRepository {
 public:
  explicit TokenRepository(Connection& c) : c_(c) {}

  Id insert(const TokenRecord& t);
  std::optional<TokenRecord> find_by_hash(const std::string& token_hash);
  std::optional<TokenRecord> find(Id id);
  void revoke(Id id, const std::string& at);
  // Revokes every live token of the user (of one kind, or all kinds), except `keep`.
  void revoke_all_for_user(Id user_id, const std::string& at, std::optional<std::string> kind = std::nullopt,
                           std::optional<Id> keep = std::nullopt);
  // Service tokens, newest first; of one user or (nullopt) of all.
  Page<TokenRecord> list_service(std::optional<Id> user_id, const std::optional<Keyset>& after, int limit);

 private:
  Connection& c_;
};

}  // namespace cuffwatch::store
