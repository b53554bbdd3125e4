// `srtc inspect FILE [--json]`: the datasets (HDF5) or HDUs (FITS) of a file with their shapes,
// types and attributes / keywords, and the srtc provenance when present.
#include <iostream>
#include <sstream>

#include "cli_common.hpp"
#include "srtc/core/error.hpp"
#include "srtc/io/atomic_file.hpp"
#include "srtc/io/fits.hpp"
#include "srtc/io/hdf5.hpp"
#include "srtc/io/json.hpp"

namespace {

using srtc::io::Json;

std::string shape_text(const std::vector<std::int64_t>& shape, const char* sep) {
  std::string s;
  for (std::size_t i = 0; i < shape.size(); ++i) s += (i ? sep : "") + std::to_string(shape[i]);
  return s.empty() ? "scalar" : s;
}

Json keyword_value(const srtc::io::FitsKeyword& kw) {
  if (const auto* s = std::get_if<std::string>(&kw.value)) return Json(*s);
  if (const auto* d = std::get_if<double>(&kw.value)) return Json(*d);
  if (const auto* i = std::get_if<std::int64_t>(&kw.value)) return Json(static_cast<long long>(*i));
  return Json(std::get<bool>(kw.value));
}

std::string keyword_text(const srtc::io::FitsKeyword& kw) {
  if (const auto* s = std::get_if<std::string>(&kw.value)) return *s;
  if (const auto* d = std::get_if<double>(&kw.value)) return srtc::io::format_double(*d);  // "40", not "40.0"
  return srtc::io::json_text(keyword_value(kw));
}

int inspect_hdf5(const std::string& path, bool json) {
  const srtc::io::Hdf5Reader r(path);
  const auto root = r.attributes("");
  const auto datasets = r.list_datasets();
  if (json) {
    Json doc = Json::object();
    doc["file"] = path;
    doc["format"] = "hdf5";
    Json attrs = Json::object();
    for (const auto& [k, v] : root) attrs[k] = v;
    doc["attributes"] = attrs;
    Json list = Json::array();
    for (const auto& d : datasets) {
      Json e = Json::object();
      e["name"] = d.name;
      e["kind"] = d.kind;
      if (d.kind != "group") {
        e["type"] = d.type;
        e["shape"] = Json(d.shape);
      }
      if (d.nnz >= 0) e["nnz"] = static_cast<long long>(d.nnz);
      Json a = Json::object();
      for (const auto& [k, v] : d.attributes) a[k] = v;
      e["attributes"] = a;
      list.push_back(e);
    }
    doc["datasets"] = list;
    std::cout << srtc::io::json_text(doc, 2) << "\n";
    return srtc::cli::kExitOk;
  }
  std::cout << path << " (HDF5)\n";
  for (const auto& [k, v] : root) std::cout << "  @" << k << " = " << v << "\n";
  for (const auto& d : datasets) {
    std::cout << "  " << d.name << "  " << d.kind;
    if (d.kind != "group") std::cout << " " << d.type << " (" << shape_text(d.shape, ", ") << ")";
    if (d.nnz >= 0) std::cout << " nnz " << d.nnz;
    std::cout << "\n";
    for (const auto& [k, v] : d.attributes)
      if (d.kind != "sparse" || (k != "format" && k != "shape")) std::cout << "      @" << k << " = " << v << "\n";
  }
  return srtc::cli::kExitOk;
}

int inspect_fits(const std::string& path, bool json) {
  const auto hdus = srtc::io::list_fits_hdus(path);
  if (json) {
    Json doc = Json::object();
    doc["file"] = path;
    doc["format"] = "fits";
    Json list = Json::array();
    for (const auto& h : hdus) {
      Json e = Json::object();
      e["index"] = h.index;
      e["type"] = h.type;
      e["extname"] = h.extname;
      e["bitpix"] = h.bitpix;
      e["naxes"] = Json(h.naxes);
      Json kws = Json::object();
      for (const auto& kw : h.header.keywords)
        if (kw.key != "COMMENT" && kw.key != "HISTORY") kws[kw.key] = keyword_value(kw);
      e["keywords"] = kws;
      list.push_back(e);
    }
    doc["hdus"] = list;
    std::cout << srtc::io::json_text(doc, 2) << "\n";
    return srtc::cli::kExitOk;
  }
  std::cout << path << " (FITS)\n";
  for (const auto& h : hdus) {
    std::cout << "  HDU " << h.index << (h.extname.empty() ? "" : " " + h.extname) << "  " << h.type;
    if (h.type == "image") std::cout << " BITPIX " << h.bitpix;
    std::cout << " NAXIS " << shape_text(h.naxes, " x ") << "\n";
    for (const auto& kw : h.header.keywords)
      std::cout << "      " << kw.key << " = " << keyword_text(kw) << (kw.comment.empty() ? "" : "  / " + kw.comment) << "\n";
  }
  return srtc::cli::kExitOk;
}

int run_inspect(const std::string& path, const srtc::cli::GlobalOptions& global) {
  if (!srtc::io::path_exists(path)) throw srtc::IoError(path + ": file not found");
  if (srtc::io::is_hdf5_file(path)) return inspect_hdf5(path, global.json);
  if (srtc::io::is_fits_file(path)) return inspect_fits(path, global.json);
  throw srtc::IoError(path + ": neither an HDF5 nor a FITS file");
}

srtc::cli::Registrar reg([](CLI::App& app, srtc::cli::GlobalOptions& global) {
  auto path = std::make_shared<std::string>();
  auto* cmd = app.add_subcommand("inspect", "List the datasets/HDUs, shapes, types and provenance of an HDF5 or FITS file");
  cmd->add_option("FILE", *path, "HDF5 (.h5) or FITS (.fits) file")->required();
  cmd->callback([path, &global] { srtc::cli::run_guarded(global, [&] { return run_inspect(*path, global); }); });
});

}  // namespace
