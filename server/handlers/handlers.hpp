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
void register_map_set_routes(Router& r, App& app);
void register_patient_map_set_routes(Router& r, App& app);
void register_patient_live_strain_routes(Router& r, App& app);
void register_model_routes(Router& r, App& app);
void register_strain_settings_routes(Router& r, App& app);
// Registers the shipped model files (models.builtin_dir) as builtin models if missing; idempotent.
void register_builtin_models(App& app);

}  // namespace cuffwatch::server
