// One registration function per API resource; each adds its routes to the router.
#pragma once

namespace cuffwatch::server {

class App;
class Router;

void register_health_routes(Router& r, App& app);
void register_auth_routes(Router& r, App& app);
void register_user_routes(Router& r, App& app);
void register_service_token_routes(Router& r, App& app);
void register_patient_routes(Router& r, App& app);
void register_session_routes(Router& r, App& app);
void register_audit_routes(Router& r, App& app);

}  // namespace cuffwatch::server
