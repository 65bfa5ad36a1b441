#include "cuffwatch/model/motion.hpp"

#include <cmath>
#include <fstream>
#include <iomanip>
#include <map>
#include <numbers>
#include <optional>
#include <sstream>

#include "cuffwatch/model/osim_reader.hpp"

namespace cuffwatch::model {

namespace {

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return {};
  return s.substr(b, s.find_last_not_of(" \t\r\n") - b + 1);
}

std::vector<std::string> split_ws(const std::string& line, bool tabs_only) {
  std::vector<std::string> out;
  if (tabs_only) {
    std::stringstream ss(line);
    for (std::string t; std::getline(ss, t, '\t');)
      if (!trim(t).empty()) out.push_back(trim(t));
    return out;
  }
  std::istringstream in(line);
  for (std::string t; in >> t;) out.push_back(t);
  return out;
}

}  // namespace

MotionTable read_motion_string(const std::string& text, const std::string& source, bool allow_non_finite_values) {
  std::istringstream in(text);
  MotionTable t;
  std::string line;
  int line_no = 0;
  long declared_rows = -1, declared_cols = -1;
  bool header_done = false, has_version = false, has_in_degrees = false;
  std::optional<bool> prose_degrees;
  auto fail = [&](const std::string& why) -> ModelError { return ModelError(source + ":" + std::to_string(line_no) + ": " + why); };
  while (std::getline(in, line)) {
    ++line_no;
    const std::string s = trim(line);
    if (s == "endheader") {
      header_done = true;
      break;
    }
    if (line_no == 1 && s.find('=') == std::string::npos) t.name = s;
    if (s.find("Angles are in degrees") != std::string::npos) prose_degrees = true;
    if (s.find("Angles are in radians") != std::string::npos) prose_degrees = false;
    const auto eq = s.find('=');
    if (eq == std::string::npos) continue;
    const std::string key = trim(s.substr(0, eq)), value = trim(s.substr(eq + 1));
    if (key == "inDegrees") {
      has_in_degrees = true;
      std::string v = value;
      for (auto& ch : v) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
      t.in_degrees = v == "yes" || v == "y" || v == "true";
    } else if (key == "version") has_version = true;
    else if (key == "nRows" || key == "datarows") declared_rows = std::atol(value.c_str());
    else if (key == "nColumns" || key == "datacolumns") declared_cols = std::atol(value.c_str());
    else if (key == "name") t.name = value;
  }
  if (!header_done) throw fail("no 'endheader' line: not an OpenSim motion or storage file");
  // OpenSim's rule without inDegrees: radians, except a legacy SIMM .mot (no version line) which is in degrees
  // unless its header says "Angles are in radians".
  if (!has_in_degrees && !has_version) {
    const bool is_mot = source.size() >= 4 && source.compare(source.size() - 4, 4, ".mot") == 0;
    t.in_degrees = prose_degrees.value_or(is_mot);
  }
  // Column labels: the first non-empty line after the header.
  std::vector<std::string> labels;
  while (labels.empty() && std::getline(in, line)) {
    ++line_no;
    labels = split_ws(line, line.find('\t') != std::string::npos);
  }
  if (labels.empty() || labels[0] != "time") throw fail("the first column must be 'time'");
  if (declared_cols > 0 && static_cast<long>(labels.size()) != declared_cols)
    throw fail("the header declares " + std::to_string(declared_cols) + " columns, the labels name " + std::to_string(labels.size()));
  t.columns.assign(labels.begin() + 1, labels.end());
  std::vector<std::vector<double>> rows;
  while (std::getline(in, line)) {
    ++line_no;
    if (trim(line).empty()) continue;
    std::istringstream row(line);
    std::vector<double> r;
    for (std::string tok; row >> tok;) {
      char* end = nullptr;
      const double v = std::strtod(tok.c_str(), &end);
      if (*end != '\0') throw fail("'" + tok + "' is not a number");
      if (!std::isfinite(v) && !allow_non_finite_values) throw fail("a value is not finite");
      if (!std::isfinite(v) && r.empty()) throw fail("a time is not finite");
      r.push_back(v);
    }
    if (r.size() != labels.size())
      throw fail("row has " + std::to_string(r.size()) + " values, expected " + std::to_string(labels.size()));
    rows.push_back(std::move(r));
  }
  if (declared_rows >= 0 && static_cast<long>(rows.size()) != declared_rows)
    throw fail("the header declares " + std::to_string(declared_rows) + " rows, the file has " + std::to_string(rows.size()));
  t.values.resize(static_cast<Eigen::Index>(rows.size()), static_cast<Eigen::Index>(t.columns.size()));
  for (std::size_t i = 0; i < rows.size(); ++i) {
    t.time.push_back(rows[i][0]);
    for (std::size_t c = 1; c < rows[i].size(); ++c) t.values(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(c - 1)) = rows[i][c];
  }
  return t;
}

MotionTable read_motion_file(const std::string& path, bool allow_non_finite_values) {
  return read_motion_string(read_text_file(path), path, allow_non_finite_values);
}

Eigen::MatrixXd coordinates_from_motion(const Model& model, const MotionTable& motion, std::vector<std::string>* missing) {
  const auto frames = static_cast<Eigen::Index>(motion.time.size());
  Eigen::MatrixXd q(frames, static_cast<Eigen::Index>(model.coordinates.size()));
  std::map<std::string, Eigen::Index> by_label;
  for (std::size_t c = 0; c < motion.columns.size(); ++c) by_label[motion.columns[c]] = static_cast<Eigen::Index>(c);
  for (std::size_t i = 0; i < model.coordinates.size(); ++i) {
    const auto& co = model.coordinates[i];
    const std::string state = "/jointset/" + model.joints[co.joint].name + "/" + co.name + "/value";
    auto it = by_label.find(co.name);
    if (it == by_label.end()) it = by_label.find(state);
    const auto col = static_cast<Eigen::Index>(i);
    if (it == by_label.end()) {
      q.col(col).setConstant(co.default_value);
      if (missing) missing->push_back(co.name);
      continue;
    }
    q.col(col) = motion.values.col(it->second);
    if (motion.in_degrees && co.motion_type == MotionType::rotational) q.col(col) *= std::numbers::pi / 180.0;
  }
  return q;
}

void write_sto(const std::string& path, const std::string& name, const std::vector<std::string>& columns,
               const std::vector<double>& time, const Eigen::MatrixXd& values, bool in_degrees, const std::vector<std::string>& notes) {
  for (const auto& n : notes)
    if (n.find_first_of("=\n\r") != std::string::npos) throw ModelError(path + ": a header note must be one line without '=': " + n);
  std::ofstream out(path);
  if (!out) throw ModelError(path + ": cannot write the file");
  out << name;
  for (const auto& n : notes) out << '\n' << n;
  out << "\nversion=1\nnRows=" << time.size() << "\nnColumns=" << columns.size() + 1
      << "\ninDegrees=" << (in_degrees ? "yes" : "no") << "\nendheader\ntime";
  for (const auto& c : columns) out << '\t' << c;
  out << '\n' << std::setprecision(16);
  for (std::size_t r = 0; r < time.size(); ++r) {
    out << time[r];
    for (Eigen::Index c = 0; c < values.cols(); ++c) out << '\t' << values(static_cast<Eigen::Index>(r), c);
    out << '\n';
  }
  if (!out) throw ModelError(path + ": write failed");
}

}  // namespace cuffwatch::model
