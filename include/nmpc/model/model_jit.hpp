// The model jit: compiles the generated C++ of a text model (text_model.hpp) with the compiler
// and flags that built nmpc, loads it, and caches the library by a hash of everything that went
// into it, as CasADi's jit and acados' generated code do.
//
//     TextModelGraph g = build_text_model_graph(spec);
//     JitLoad load;
//     std::unique_ptr<Model> m = compile_text_model(g, JitOptions::from_environment(), &load);
//     // load.cache_hit: found compiled; load.seconds: time to get the model
//
// The cache key hashes the generated source, the compiler (path, size and modification time),
// the flags, the nmpc version and the contents of the nmpc headers the source includes; a hit is
// checked byte for byte against the stored source and by the library's own record of its key, so
// a stale or foreign file is recompiled, never loaded. Writers compile under a name of their own
// and rename into place (atomic), so processes compiling the same model at once are safe.
//
// Environment: NMPC_CXX (the compiler), NMPC_CXXFLAGS (added flags, split at spaces),
// NMPC_CACHE_DIR (the cache; default $XDG_CACHE_HOME/nmpc or ~/.cache/nmpc), NMPC_INCLUDE_DIR
// (where nmpc's headers are).
//
// Common mistakes: a library is never unloaded (its models may outlive any owner); the cache
// directory must belong to the user and not be writable by others (it holds code that is loaded).
#pragma once

#include "nmpc/model/stage_function.hpp"
#include "nmpc/model/text_model.hpp"

#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace nmpc {

/// A text model that could not be compiled or loaded (exit status 1 on the command line: the
/// input was valid, the machine could not build it). what() holds the compiler's first lines.
class JitError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct JitOptions {
  std::string compiler;                ///< the C++ compiler
  std::vector<std::string> flags;      ///< compile flags (the build's, then NMPC_CXXFLAGS)
  std::vector<std::string> include_dirs;  ///< nmpc's headers and Eigen's
  std::filesystem::path cache_dir;
  double timeout_s = 300.0;            ///< a compile running longer is stopped
  /// The build's compiler, flags and include directories, overridden by the environment.
  static JitOptions from_environment();
};

/// How a model was obtained.
struct JitLoad {
  bool cache_hit = false;   ///< the library was in the cache (no compiler run)
  double seconds = 0.0;     ///< wall time of compile_text_model
  std::string key;          ///< the cache key
  std::filesystem::path library;
};

/// The model as a Model (OdeModel of the generated functor). Throws JitError.
std::unique_ptr<Model> compile_text_model(const TextModelGraph& model, const JitOptions& options,
                                          JitLoad* load = nullptr);
inline std::unique_ptr<Model> compile_text_model(const TextModelGraph& model) {
  return compile_text_model(model, JitOptions::from_environment());
}

/// A stage function's graph (build_text_function_graph) as an AdStageFunction of the generated
/// functor, with the graph's parameter values. Throws JitError.
std::unique_ptr<StageFunction> compile_text_function(const TextModelGraph& function, const JitOptions& options,
                                                     JitLoad* load = nullptr);

}  // namespace nmpc
