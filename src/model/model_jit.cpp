#include "nmpc/model/model_jit.hpp"

#include "nmpc/core/cpu_features.hpp"
#include "nmpc/core/hash.hpp"
#include "nmpc/core/subprocess.hpp"
#include "nmpc_jit_config.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <dlfcn.h>
#include <fstream>
#include <map>
#include <mutex>
#include <sstream>
#include <sys/stat.h>
#include <unistd.h>

namespace nmpc {
namespace fs = std::filesystem;

namespace {

std::vector<std::string> split_words(const std::string& s, char sep1, char sep2) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : s) {
    if (c == sep1 || c == sep2) {
      if (!cur.empty()) out.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  if (!cur.empty()) out.push_back(cur);
  return out;
}

std::string env(const char* name) {
  const char* v = std::getenv(name);
  return v == nullptr ? std::string() : std::string(v);
}

std::string read_file(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  if (!f) return {};
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

// The directory holding nmpc/model/ode_model.hpp: the environment's, then the installed one next
// to this library, the install prefix's, and the source tree's.
std::string find_nmpc_include() {
  std::vector<std::string> candidates;
  if (std::string e = env("NMPC_INCLUDE_DIR"); !e.empty()) candidates.push_back(e);
  Dl_info self{};
  if (dladdr(reinterpret_cast<void*>(&find_nmpc_include), &self) != 0 && self.dli_fname != nullptr) {
    const fs::path lib = fs::path(self.dli_fname).parent_path();
    candidates.push_back((lib.parent_path() / "include").string());
  }
  candidates.push_back(NMPC_JIT_INSTALL_INCLUDE);
  candidates.push_back(NMPC_JIT_SOURCE_INCLUDE);
  std::error_code ec;
  for (const std::string& c : candidates)
    if (fs::is_regular_file(fs::path(c) / "nmpc" / "model" / "ode_model.hpp", ec)) return c;
  throw JitError("cannot find nmpc's headers (nmpc/model/ode_model.hpp) to compile a text model; looked in " +
                 [&] {
                   std::string s;
                   for (const std::string& c : candidates) s += (s.empty() ? "" : ", ") + c;
                   return s;
                 }() +
                 "; set NMPC_INCLUDE_DIR");
}

// What the generated source includes, read now: a change of these headers is a change of the key.
std::string header_digest(const std::string& include_dir) {
  Hash128 h;
  std::vector<fs::path> files;
  std::error_code ec;
  for (const char* sub : {"nmpc/model", "nmpc/core"})
    for (const auto& entry : fs::directory_iterator(fs::path(include_dir) / sub, ec))
      if (entry.path().extension() == ".hpp") files.push_back(entry.path());
  std::sort(files.begin(), files.end());
  for (const fs::path& f : files) {
    h.add(f.filename().string());
    h.add(read_file(f));
  }
  return h.hex();
}

std::string resolve_program(const std::string& program) {
  if (program.find('/') != std::string::npos) return program;
  for (const std::string& dir : split_words(env("PATH"), ':', ':')) {
    const fs::path p = fs::path(dir) / program;
    if (access(p.c_str(), X_OK) == 0) return p.string();
  }
  return program;
}

std::string compiler_identity(const std::string& compiler) {
  const std::string path = resolve_program(compiler);
  std::error_code ec;
  const fs::path real = fs::canonical(path, ec);
  struct stat st{};
  if (stat((ec ? fs::path(path) : real).c_str(), &st) != 0) return path + " (not found)";
  return (ec ? path : real.string()) + " size " + std::to_string(st.st_size) + " mtime " +
         std::to_string(static_cast<long long>(st.st_mtime));
}

// The cache directory, made if missing; refused if another user could write code into it.
void prepare_cache_dir(const fs::path& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw JitError("cannot create the model cache directory " + dir.string() + ": " + ec.message());
  struct stat st{};
  if (stat(dir.c_str(), &st) != 0 || !S_ISDIR(st.st_mode))
    throw JitError("the model cache " + dir.string() + " is not a directory");
  if (st.st_uid != geteuid())
    throw JitError("the model cache directory " + dir.string() +
                   " belongs to another user: refusing to load code from it (set NMPC_CACHE_DIR)");
  if ((st.st_mode & (S_IWGRP | S_IWOTH)) != 0) {
    if (chmod(dir.c_str(), st.st_mode & ~static_cast<mode_t>(S_IWGRP | S_IWOTH)) != 0)
      throw JitError("the model cache directory " + dir.string() + " is writable by others and cannot be fixed");
  }
}

using CreateFn = void* (*)(const ModelInfo*);
using AbiFn = int (*)();
using KeyFn = const char* (*)();

// Opens a library and checks that it is the one for `key`; nullptr (and why) otherwise.
CreateFn open_library(const fs::path& path, const std::string& key, std::string& why) {
  void* handle = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (handle == nullptr) {
    const char* e = dlerror();
    why = e != nullptr ? e : "dlopen failed";
    return nullptr;
  }
  auto abi = reinterpret_cast<AbiFn>(dlsym(handle, "nmpc_text_model_abi"));
  auto key_fn = reinterpret_cast<KeyFn>(dlsym(handle, "nmpc_text_model_key"));
  auto create = reinterpret_cast<CreateFn>(dlsym(handle, "nmpc_text_model_create"));
  if (abi == nullptr || key_fn == nullptr || create == nullptr || abi() != kTextModelAbi ||
      std::string(key_fn()) != key) {
    why = "not the library of this model";
    dlclose(handle);
    return nullptr;
  }
  return create;  // never closed: the models it makes may live as long as the process
}

std::string first_lines(const std::string& text, int lines) {
  std::string out;
  int n = 0;
  for (char c : text) {
    if (c == '\n') {
      if (++n == lines) break;
      out += " | ";
    } else {
      out += c;
    }
  }
  return out;
}

std::mutex& jit_mutex() {
  static std::mutex m;
  return m;
}
std::map<std::string, CreateFn>& loaded() {
  static std::map<std::string, CreateFn> m;
  return m;
}

}  // namespace

JitOptions JitOptions::from_environment() {
  JitOptions o;
  o.compiler = env("NMPC_CXX").empty() ? std::string(NMPC_JIT_CXX) : env("NMPC_CXX");
  o.flags = split_words(NMPC_JIT_FLAGS, '\n', '\n');
  // On a CPU with AVX2 and FMA the model's Dual arithmetic is vectorized four doubles wide; with
  // no contraction into fused multiply-adds every operation rounds as in the baseline build, so
  // the numbers are the same bits. The flags are part of the cache key: a library built with them
  // is never loaded where the CPU lacks them.
  if (cpu_has_avx2_fma())
    for (const char* f : {"-mavx2", "-mfma", "-ffp-contract=off"}) o.flags.emplace_back(f);
  for (const std::string& f : split_words(env("NMPC_CXXFLAGS"), ' ', '\t')) o.flags.push_back(f);
  if (std::string d = env("NMPC_CACHE_DIR"); !d.empty()) {
    o.cache_dir = d;
  } else if (std::string x = env("XDG_CACHE_HOME"); !x.empty() && x[0] == '/') {
    o.cache_dir = fs::path(x) / "nmpc" / "models";
  } else if (std::string h = env("HOME"); !h.empty() && h[0] == '/') {
    o.cache_dir = fs::path(h) / ".cache" / "nmpc" / "models";
  } else {
    o.cache_dir = fs::temp_directory_path() / ("nmpc-cache-" + std::to_string(geteuid())) / "models";
  }
  return o;
}

namespace {

// The generated library's create function for `model` of `kind`: from this process's table, the
// cache, or the compiler.
CreateFn load_generated(const TextModelGraph& model, GeneratedCode kind, const JitOptions& options, JitLoad& info,
                        fs::path& so_out) {
  std::lock_guard<std::mutex> lock(jit_mutex());
  if (options.compiler.empty()) throw JitError("no C++ compiler is set to compile the text model (set NMPC_CXX)");

  std::vector<std::string> include_dirs = options.include_dirs;
  if (include_dirs.empty()) include_dirs = {find_nmpc_include(), NMPC_JIT_EIGEN_INCLUDE};

  // The key: everything that goes into the library.
  Hash128 h;
  h.add(std::string("nmpc ") + NMPC_JIT_VERSION + " abi " + std::to_string(kTextModelAbi));
  h.add(compiler_identity(options.compiler));
  for (const std::string& f : options.flags) h.add(f);
  for (const std::string& d : include_dirs) {
    h.add(d);
    h.add(header_digest(d));
  }
  h.add(generate_text_model_code(model, "", kind));
  const std::string key = h.hex();
  const std::string source = generate_text_model_code(model, key, kind);

  info.key = key;
  const fs::path so = options.cache_dir / (key + ".so");
  const fs::path cpp = options.cache_dir / (key + ".cpp");
  info.library = so;

  CreateFn create = nullptr;
  if (auto it = loaded().find(key); it != loaded().end()) {
    create = it->second;
    info.cache_hit = true;
  }
  if (create == nullptr) {
    prepare_cache_dir(options.cache_dir);
    std::error_code ec;
    std::string why;
    if (fs::is_regular_file(so, ec) && read_file(cpp) == source) create = open_library(so, key, why);
    info.cache_hit = create != nullptr;
  }
  if (create == nullptr) {
    // Compile under names of this process's own, then rename into place (atomic): a process
    // compiling the same model at the same time writes identical files.
    static std::atomic<unsigned> counter{0};
    const std::string tmp =
        key + ".tmp." + std::to_string(getpid()) + "." + std::to_string(counter.fetch_add(1));
    const fs::path tmp_cpp = options.cache_dir / (tmp + ".cpp");
    const fs::path tmp_so = options.cache_dir / (tmp + ".so");
    const fs::path log = options.cache_dir / (tmp + ".log");
    {
      std::ofstream f(tmp_cpp, std::ios::binary);
      f << source;
      if (!f) throw JitError("cannot write " + tmp_cpp.string());
    }
    std::vector<std::string> argv{options.compiler};
    for (const std::string& f : options.flags) argv.push_back(f);
    for (const std::string& d : include_dirs) argv.push_back("-I" + d);
    argv.insert(argv.end(), {"-o", tmp_so.string(), tmp_cpp.string()});
    const ProcessResult r = run_process(argv, log, log, options.timeout_s);
    std::error_code ec;
    if (!r.started) {
      fs::remove(tmp_cpp, ec);
      fs::remove(log, ec);
      throw JitError("compiling the text model: " + r.error + " (set NMPC_CXX to a C++ compiler)");
    }
    if (r.timed_out || r.exit_code != 0) {
      const fs::path kept = options.cache_dir / (key + ".error.log");
      fs::rename(log, kept, ec);
      fs::remove(tmp_so, ec);
      fs::remove(tmp_cpp, ec);
      char limit[32];
      std::snprintf(limit, sizeof limit, "%g", options.timeout_s);
      const std::string what = r.timed_out ? std::string("was stopped after ") + limit + " s (the model may be too large)"
                                           : r.signal != 0 ? "was killed by signal " + std::to_string(r.signal)
                                                           : "failed (exit " + std::to_string(r.exit_code) + ")";
      const std::string output = first_lines(read_file(kept), 4);
      throw JitError("compiling the text model with " + options.compiler + " " + what +
                     (output.empty() ? std::string() : ": " + output) + " (full log: " + kept.string() + ")");
    }
    std::string why;
    create = open_library(tmp_so, key, why);
    if (create == nullptr) {
      fs::remove(tmp_so, ec);
      fs::remove(tmp_cpp, ec);
      throw JitError("loading the compiled text model " + tmp_so.string() + ": " + why);
    }
    fs::rename(tmp_so, so, ec);
    if (!ec) fs::rename(tmp_cpp, cpp, ec);
    fs::remove(tmp_cpp, ec);
    fs::remove(log, ec);
  }
  loaded()[key] = create;
  so_out = so;
  return create;
}

}  // namespace

std::unique_ptr<Model> compile_text_model(const TextModelGraph& model, const JitOptions& options, JitLoad* load) {
  const auto start = std::chrono::steady_clock::now();
  JitLoad info;
  fs::path so;
  const CreateFn create = load_generated(model, GeneratedCode::Model, options, info, so);
  std::unique_ptr<Model> m(static_cast<Model*>(create(&model.info)));
  if (m == nullptr) throw JitError("the compiled text model " + so.string() + " could not be created");
  if (m->nx() != model.nx() || m->nu() != model.nu())
    throw JitError("the compiled text model " + so.string() + " has other sizes than the model");
  info.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (load != nullptr) *load = info;
  return m;
}

std::unique_ptr<StageFunction> compile_text_function(const TextModelGraph& function, const JitOptions& options,
                                                     JitLoad* load) {
  const auto start = std::chrono::steady_clock::now();
  JitLoad info;
  fs::path so;
  const CreateFn create = load_generated(function, GeneratedCode::StageFunction, options, info, so);
  std::unique_ptr<StageFunction> h(static_cast<StageFunction*>(create(&function.info)));
  if (h == nullptr) throw JitError("the compiled constraint function " + so.string() + " could not be created");
  if (h->nx() != function.nx() || h->nu() != function.nu() || h->ny() != static_cast<int>(function.outputs.size()))
    throw JitError("the compiled constraint function " + so.string() + " has other sizes than its expressions");
  info.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (load != nullptr) *load = info;
  return h;
}

}  // namespace nmpc
