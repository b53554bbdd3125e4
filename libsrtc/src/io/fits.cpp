// FITS images and cubes with cfitsio (kept out of the public header).
#include "srtc/io/fits.hpp"

#include <fitsio.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>
#include <vector>

#include "srtc/core/error.hpp"
#include "srtc/core/shape.hpp"
#include "srtc/io/atomic_file.hpp"

namespace srtc::io {
namespace {

std::string upper(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return s;
}

/// cfitsio's status text plus its message stack ("tried to move past end of file").
std::string fits_error_text(int status) {
  char text[FLEN_STATUS] = {};
  fits_get_errstatus(status, text);
  std::string out = text;
  char msg[FLEN_ERRMSG];
  std::string stack;
  while (fits_read_errmsg(msg)) {
    if (!stack.empty()) stack += "; ";
    stack += msg;
  }
  if (!stack.empty() && stack != out) out += " [" + stack + "]";
  return out;
}

/// Owns a fitsfile*; closing errors are ignored (the file is being abandoned).
struct FitsHandle {
  fitsfile* f = nullptr;
  ~FitsHandle() { close_quietly(); }
  void close_quietly() {
    if (f) {
      int status = 0;
      fits_close_file(f, &status);
      f = nullptr;
    }
  }
};

void check(int status, const std::string& path, const std::string& what) {
  if (status != 0) throw IoError(path + ": " + what + " (" + fits_error_text(status) + ")");
}

/// The check of a write-side cfitsio call at a fault-injection stage (atomic_file.hpp): the
/// IoError names the final file, the step and the cause; the temporary is removed by AtomicFile.
/// Call it right after the cfitsio call: cfitsio reports a failed fwrite/fflush/fclose as
/// WRITE_ERROR or FILE_NOT_CLOSED without the system's cause, which errno still holds.
void check_write(int status, const AtomicFile& atomic, const std::string& what, const char* stage = "write") {
  const int err = errno;
  const bool injected = status == 0 && inject_fault(stage);
  if (status == 0 && !injected) return;
  std::string cause = injected ? std::string(std::strerror(ENOSPC)) + " (SRTC_FAULT_INJECT)" : fits_error_text(status);
  const bool io_status = status == WRITE_ERROR || status == FILE_NOT_CLOSED || status == FILE_NOT_CREATED;
  if (!injected && io_status && err != 0) cause = std::string(std::strerror(err)) + " (cfitsio: " + cause + ")";
  throw IoError(atomic.failure(what, cause));
}

/// DATASUM and CHECKSUM of the current HDU (FITS checksum convention); after its data is written.
void write_checksum(fitsfile* f, const AtomicFile& atomic, const std::string& what) {
  int status = 0;
  fits_write_chksum(f, &status);
  check_write(status, atomic, "checksum of the " + what);
}

/// Verifies DATASUM/CHECKSUM of the current HDU (index: 0 = primary). A wrong sum is an IoError
/// naming the file and the HDU; an HDU without the keywords (older srtc, foreign files) is read
/// as before (libsrtc/doc/file_formats.md).
void verify_checksum(fitsfile* f, const std::string& path) {
  int status = 0, dataok = 0, hduok = 0, hdu = 0;
  fits_get_hdu_num(f, &hdu);
  fits_verify_chksum(f, &dataok, &hduok, &status);
  check(status, path, "cannot read HDU " + std::to_string(hdu - 1) + " to verify its checksum, the file is truncated or corrupt");
  if (dataok < 0 || hduok < 0) {
    char extname[FLEN_VALUE] = {};
    int st = 0;
    fits_read_key(f, TSTRING, "EXTNAME", extname, nullptr, &st);
    if (st) fits_clear_errmsg();
    const std::string name = hdu == 1 ? "the primary HDU" : "HDU " + std::to_string(hdu - 1) +
                                                               (extname[0] ? " (EXTNAME " + std::string(extname) + ")" : "");
    throw IoError(expected_got(path + ": " + name + (dataok < 0 ? " DATASUM" : " CHECKSUM"), "the sum of its bytes",
                               "another value", "the file is corrupt (a changed bit); rewrite it with srtc"));
  }
}

/// Keywords cfitsio writes from the data layout; they are not part of FitsHeader.
bool is_structural(const std::string& key) {
  static const char* const kStructural[] = {"SIMPLE",   "BITPIX",   "NAXIS",    "EXTEND",  "PCOUNT",
                                            "GCOUNT",   "XTENSION", "END",      "BSCALE",  "BZERO",
                                            "CONTINUE", "LONGSTRN", "CHECKSUM", "DATASUM"};
  for (const char* k : kStructural)
    if (key == k) return true;
  if (key.rfind("NAXIS", 0) == 0 && key.size() > 5 && std::all_of(key.begin() + 5, key.end(), ::isdigit)) return true;
  return false;
}

/// 'it''s  ' -> it's (FITS string value: quotes doubled, trailing blanks not significant).
std::string unquote(const std::string& v) {
  std::string s = v;
  if (s.size() >= 2 && s.front() == '\'' && s.back() == '\'') s = s.substr(1, s.size() - 2);
  std::string out;
  for (std::size_t i = 0; i < s.size(); ++i) {
    out += s[i];
    if (s[i] == '\'' && i + 1 < s.size() && s[i + 1] == '\'') ++i;
  }
  while (!out.empty() && out.back() == ' ') out.pop_back();
  return out;
}

void write_header(fitsfile* f, const FitsHeader& header, const AtomicFile& atomic) {
  int status = 0;
  bool warned = false;
  for (const auto& kw : header.keywords) {
    const std::string key = kw.key;
    char* comment = const_cast<char*>(kw.comment.c_str());
    if (upper(key) == "COMMENT" || upper(key) == "HISTORY") {
      const auto* s = std::get_if<std::string>(&kw.value);
      const std::string text = s ? *s : kw.comment;
      if (upper(key) == "COMMENT") fits_write_comment(f, text.c_str(), &status);
      else fits_write_history(f, text.c_str(), &status);
    } else if (const auto* s = std::get_if<std::string>(&kw.value)) {
      if (s->size() > 68 && !warned) {  // longer than one card: the CONTINUE convention
        fits_write_key_longwarn(f, &status);
        warned = true;
      }
      fits_write_key_longstr(f, key.c_str(), s->c_str(), comment, &status);
    } else if (const auto* d = std::get_if<double>(&kw.value)) {
      // 17 significant digits: the value reads back bit-exact.
      constexpr int kRoundTripDigits = -17;
      fits_write_key_dbl(f, key.c_str(), *d, kRoundTripDigits, comment, &status);
    } else if (const auto* i = std::get_if<std::int64_t>(&kw.value)) {
      LONGLONG v = *i;
      fits_write_key(f, TLONGLONG, key.c_str(), &v, comment, &status);
    } else if (const auto* b = std::get_if<bool>(&kw.value)) {
      int v = *b ? 1 : 0;
      fits_write_key(f, TLOGICAL, key.c_str(), &v, comment, &status);
    }
    check_write(status, atomic, "keyword " + key);
  }
}

FitsHeader read_header(fitsfile* f, const std::string& path) {
  FitsHeader header;
  int status = 0, nkeys = 0, more = 0;
  fits_get_hdrspace(f, &nkeys, &more, &status);
  check(status, path, "cannot read the header");
  for (int i = 1; i <= nkeys; ++i) {
    char name[FLEN_KEYWORD] = {}, value[FLEN_VALUE] = {}, comment[FLEN_COMMENT] = {};
    fits_read_keyn(f, i, name, value, comment, &status);
    check(status, path, "cannot read keyword " + std::to_string(i));
    const std::string key = name;
    if (key.empty() || is_structural(key)) continue;
    if (key == "COMMENT" || key == "HISTORY") {
      // cfitsio's two boilerplate cards of every new file (the FITS standard reference).
      const std::string text = comment;
      if (text.find("FITS (Flexible Image Transport System) format") != std::string::npos ||
          text.find("376, page 359; bibcode") != std::string::npos)
        continue;
      header.keywords.push_back({key, text, ""});
      continue;
    }
    if (value[0] == '\0') continue;  // a keyword without value
    char type = 'C';
    fits_get_keytype(value, &type, &status);
    if (status) {
      status = 0;
      fits_clear_errmsg();
      header.keywords.push_back({key, std::string(value), comment});
      continue;
    }
    FitsKeyword kw{key, std::string(), comment};
    if (type == 'C') {
      char* longstr = nullptr;
      fits_read_key_longstr(f, name, &longstr, nullptr, &status);
      if (status == 0 && longstr) {
        kw.value = std::string(longstr);
      } else {  // fall back to the card's own text
        status = 0;
        fits_clear_errmsg();
        kw.value = unquote(value);
      }
      if (longstr) fits_free_memory(longstr, &status);
    } else if (type == 'L') {
      kw.value = std::string(value) == "T";
    } else if (type == 'I' || type == 'F') {
      // A corrupt card that cfitsio still calls numeric ("~m", "1E999") keeps its text: reading a
      // header never ends in std::invalid_argument / std::out_of_range (found by tests/fuzz).
      std::string v = value;
      std::replace(v.begin(), v.end(), 'D', 'E');  // Fortran exponent
      kw.value = v;
      try {
        if (type == 'I') kw.value = static_cast<std::int64_t>(std::stoll(v));
      } catch (const std::exception&) {
      }
      if (!std::holds_alternative<std::int64_t>(kw.value)) {
        try {
          kw.value = std::stod(v);  // 'F', or an integer beyond 64 bits: keep it as a number
        } catch (const std::exception&) {
          kw.value = std::string(value);
        }
      }
    } else {
      kw.value = std::string(value);  // complex: keep the text
    }
    header.keywords.push_back(std::move(kw));
  }
  return header;
}

// ------------------------------------------------------------------------------------------------
// The header cards, checked before cfitsio parses them.
//
// cfitsio copies some keyword values into fixed-size buffers of its column structure (a TTYPEn
// value of 71 unquoted characters overflowed the 70-byte column name in ffgtbp when cfitsio moved
// to a binary-table HDU: `*** buffer overflow detected ***`, found by tests/fuzz/fits_fuzz.cpp).
// So every header of the file is walked here first, with the FITS card rules (FITS 4.0, section
// 4): a card is 80 printable ASCII characters; "= " in columns 9-10 introduces a value, which is
// a quoted string (closed on the card, '' an escaped quote), a logical T/F, an integer, a real or
// a complex "(re, im)", or empty; the keywords whose value the standard defines as a string
// (XTENSION, EXTNAME, BUNIT, TTYPEn, TFORMn, TUNITn, TDIMn, TDISPn, CTYPEn, CUNITn) hold a quoted
// string; a TFORMn holds at most 9 characters (cfitsio's tform buffer); TFIELDS is an integer
// in 0-999 (cfitsio allocates that many column structures as it reads the card). A header that breaks a
// rule is refused naming the HDU, the card, the keyword and the rule. The walk follows the data
// sizes of BITPIX / NAXISn / PCOUNT / GCOUNT; what it cannot follow (a truncated file, a size it
// cannot parse) ends the walk and is left to cfitsio, which reports such structure errors itself.

constexpr std::int64_t kFitsBlock = 2880;
constexpr int kMaxHdus = 1000;  // cfitsio's MAXHDU

std::string rtrim(std::string s) {
  while (!s.empty() && s.back() == ' ') s.pop_back();
  return s;
}

bool all_digits(const std::string& s, std::size_t from, std::size_t to) {
  if (from >= to) return false;
  for (std::size_t i = from; i < to; ++i)
    if (!std::isdigit(static_cast<unsigned char>(s[i]))) return false;
  return true;
}

/// FITS integer or real: [+-] digits [. digits] [E|D [+-] digits], or [+-] . digits [...].
bool is_fits_number(const std::string& t) {
  std::size_t i = 0;
  if (i < t.size() && (t[i] == '+' || t[i] == '-')) ++i;
  const std::size_t int_start = i;
  while (i < t.size() && std::isdigit(static_cast<unsigned char>(t[i]))) ++i;
  bool digits = i > int_start;
  if (i < t.size() && t[i] == '.') {
    const std::size_t frac_start = ++i;
    while (i < t.size() && std::isdigit(static_cast<unsigned char>(t[i]))) ++i;
    digits = digits || i > frac_start;
  }
  if (!digits) return false;
  if (i < t.size() && (t[i] == 'E' || t[i] == 'e' || t[i] == 'D' || t[i] == 'd')) {
    ++i;
    if (i < t.size() && (t[i] == '+' || t[i] == '-')) ++i;
    if (!all_digits(t, i, t.size())) return false;
    i = t.size();
  }
  return i == t.size();
}

bool is_string_keyword(const std::string& key) {
  if (key == "XTENSION" || key == "EXTNAME" || key == "BUNIT") return true;
  for (const char* prefix : {"TTYPE", "TFORM", "TUNIT", "TDIM", "TDISP", "CTYPE", "CUNIT"}) {
    const std::size_t n = std::strlen(prefix);
    if (key.size() > n && key.compare(0, n, prefix) == 0 && all_digits(key, n, key.size())) return true;
  }
  return false;
}

struct CardValue {
  bool is_string = false;
  std::string text;  ///< the string's content (unescaped, trailing blanks removed) or the token
};

/// Parses the value field of a card (after "= "); throws naming `where` when it breaks a rule.
CardValue parse_card_value(const std::string& field, const std::string& where) {
  std::size_t i = field.find_first_not_of(' ');
  CardValue v;
  if (i == std::string::npos || field[i] == '/') return v;  // an undefined value
  if (field[i] == '\'') {
    std::string content;
    std::size_t j = i + 1;
    for (;; ++j) {
      if (j >= field.size()) throw IoError(where + ": its string value has no closing quote on the card");
      if (field[j] == '\'') {
        if (j + 1 < field.size() && field[j + 1] == '\'') {
          content += '\'';
          ++j;
          continue;
        }
        break;
      }
      content += field[j];
    }
    const std::size_t rest = field.find_first_not_of(' ', j + 1);
    if (rest != std::string::npos && field[rest] != '/')
      throw IoError(where + ": text after its closing quote is neither blank nor a '/' comment");
    v.is_string = true;
    v.text = rtrim(content);
    return v;
  }
  const std::size_t slash = field.find('/', i);
  v.text = rtrim(field.substr(i, slash == std::string::npos ? std::string::npos : slash - i));
  const std::string& t = v.text;
  const bool logical = t == "T" || t == "F";
  const bool complex = t.size() >= 5 && t.front() == '(' && t.back() == ')' && t.find(',') != std::string::npos;
  if (!logical && !complex && !is_fits_number(t))
    throw IoError(where + ": its value '" + t + "' is not a quoted string, a logical (T/F), a number or a complex (re, im)");
  return v;
}

/// An integer keyword of the structure (BITPIX, NAXISn, PCOUNT, GCOUNT); nullopt if not one.
std::optional<std::int64_t> structure_integer(const CardValue& v) {
  if (v.is_string || v.text.empty() || v.text.size() > 18) return std::nullopt;
  const std::size_t start = (v.text[0] == '+' || v.text[0] == '-') ? 1 : 0;
  if (!all_digits(v.text, start, v.text.size())) return std::nullopt;
  return std::stoll(v.text);
}

void check_raw_headers(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return;  // open_for_reading reports it through cfitsio
  in.seekg(0, std::ios::end);
  const std::int64_t size = static_cast<std::int64_t>(in.tellg());
  std::int64_t pos = 0;
  for (int hdu = 0; hdu < kMaxHdus && pos + kFitsBlock <= size; ++hdu) {
    std::int64_t bitpix = 0, naxis = -1, pcount = 0, gcount = 1;
    std::vector<std::int64_t> naxes;
    bool structure_ok = true, end = false;
    for (int card_no = 1; !end; ++card_no) {
      if ((card_no - 1) % 36 == 0) {
        if (pos + kFitsBlock > size) return;  // truncated header: cfitsio's error
        pos += kFitsBlock;
      }
      std::array<char, 80> raw{};
      in.seekg(pos - kFitsBlock + 80 * ((card_no - 1) % 36));
      if (!in.read(raw.data(), 80)) return;
      const std::string card(raw.data(), 80);
      const std::string where = path + ": HDU " + std::to_string(hdu) + ", header card " + std::to_string(card_no);
      if (card_no == 1 && hdu > 0 && card.compare(0, 9, "XTENSION=") != 0) return;  // junk after the last HDU
      for (std::size_t c = 0; c < card.size(); ++c) {
        const auto b = static_cast<unsigned char>(card[c]);
        if (b < 0x20 || b > 0x7E) {
          char hex[8];
          std::snprintf(hex, sizeof hex, "0x%02X", b);
          const std::string named = c >= 8 ? where + " (" + rtrim(card.substr(0, 8)) + ")" : where;
          throw IoError(named + ": byte " + hex + " at column " + std::to_string(c + 1) +
                        " (a FITS header card is printable ASCII, 0x20-0x7E)");
        }
      }
      const std::string key = rtrim(card.substr(0, 8));
      // FITS 4.0, 4.1.2.1: a keyword name is A-Z, 0-9, '-' and '_', left-justified, blank-padded
      // (cfitsio matches names without regard to case, so "tfields" would reach its TFIELDS code).
      for (std::size_t c = 0; c < key.size(); ++c) {
        const char k = key[c];
        if (!((k >= 'A' && k <= 'Z') || (k >= '0' && k <= '9') || k == '-' || k == '_'))
          throw IoError(where + ": keyword name '" + key + "' holds '" + std::string(1, k) + "' at column " +
                        std::to_string(c + 1) + " (a keyword name is A-Z, 0-9, '-' or '_', left-justified)");
      }
      if (key == "END") {
        end = true;
        break;
      }
      if (key.empty() || key == "COMMENT" || key == "HISTORY" || key == "CONTINUE") continue;
      std::string field;
      if (key == "HIERARCH") {
        const std::size_t eq = card.find('=', 8);
        if (eq == std::string::npos) continue;
        field = card.substr(eq + 1);
      } else if (card[8] == '=') {
        if (card[9] != ' ')
          throw IoError(where + " (" + key + "): '=' in column 9 is not followed by a blank in column 10 "
                        "(the value indicator is \"= \")");
        field = card.substr(10);
      } else {
        continue;  // a commentary card
      }
      const std::string named = where + " (" + key + ")";
      const CardValue v = parse_card_value(field, named);
      if (is_string_keyword(key) && !v.is_string && !v.text.empty())
        throw IoError(named + ": the value '" + v.text + "' must be a quoted string");
      if (key.compare(0, 5, "TFORM") == 0 && is_string_keyword(key) && v.text.size() > 9)
        throw IoError(named + ": the format '" + v.text + "' is longer than 9 characters (cfitsio's limit)");
      if (key == "TFIELDS") {
        // cfitsio allocates TFIELDS column structures when it reads the card (a value of 9.4e13
        // asked calloc for 15 PB, found by tests/fuzz/fits_fuzz.cpp); the standard's range is 0-999.
        const auto n = structure_integer(v);
        if (!n || *n < 0 || *n > 999)
          throw IoError(named + ": the number of table columns '" + v.text + "' is not an integer in 0-999 (FITS 4.0, 7.2.1)");
      }
      auto integer = [&](std::int64_t& out) {
        const auto value = structure_integer(v);
        if (value) out = *value;
        else structure_ok = false;
      };
      if (key == "BITPIX") integer(bitpix);
      else if (key == "NAXIS") integer(naxis);
      else if (key == "PCOUNT") integer(pcount);
      else if (key == "GCOUNT") integer(gcount);
      else if (key.size() > 5 && key.compare(0, 5, "NAXIS") == 0 && all_digits(key, 5, key.size())) {
        std::int64_t n = 0;
        integer(n);
        naxes.push_back(n);
      }
    }
    // Follow the data to the next header; anything odd is cfitsio's to report.
    if (!structure_ok || naxis < 0 || naxis > 999 || static_cast<std::int64_t>(naxes.size()) != naxis) return;
    if (bitpix == 0 || pcount < 0 || gcount < 0) return;
    std::int64_t elements = naxis > 0 ? 1 : 0;
    for (std::int64_t n : naxes) {
      if (n < 0 || (n > 0 && elements > size / n)) return;  // beyond the file: cfitsio's error
      elements *= n;
    }
    const std::int64_t bytes = std::abs(bitpix) / 8 * gcount * (pcount + elements);
    if (bytes < 0 || bytes > size) return;
    pos += (bytes + kFitsBlock - 1) / kFitsBlock * kFitsBlock;
  }
}

FitsHandle open_for_reading(const std::string& path) {
  if (!path_exists(path)) throw IoError(path + ": file not found");
  if (!is_fits_file(path)) throw IoError(path + ": not a FITS file (it does not start with SIMPLE  =)");
  check_raw_headers(path);
  FitsHandle h;
  int status = 0;
  fits_open_diskfile(&h.f, path.c_str(), READONLY, &status);
  if (status) {
    h.f = nullptr;
    throw IoError(path + ": cannot open FITS file, it is truncated or corrupt (" + fits_error_text(status) + ")");
  }
  return h;
}

/// Moves to the first HDU holding an image with data (the primary unless it is empty).
void move_to_image(fitsfile* f, const std::string& path) {
  int status = 0, naxis = 0;
  fits_get_img_dim(f, &naxis, &status);
  check(status, path, "cannot read the image dimensions");
  if (naxis > 0) return;
  int hdutype = 0;
  fits_movabs_hdu(f, 2, &hdutype, &status);
  if (status || hdutype != IMAGE_HDU) {
    fits_clear_errmsg();
    throw IoError(path + ": no image data (the primary HDU is empty and HDU 1 is not an image)");
  }
}

struct ImageParams {
  int bitpix = 0;
  std::vector<long> naxes;
};

ImageParams image_params(fitsfile* f, const std::string& path) {
  constexpr int kMaxDims = 9;  // FITS allows 999; srtc reads at most cubes
  int status = 0, bitpix = 0, naxis = 0;
  long naxes[kMaxDims] = {};
  fits_get_img_param(f, kMaxDims, &bitpix, &naxis, naxes, &status);
  check(status, path, "cannot read the image parameters");
  return {bitpix, std::vector<long>(naxes, naxes + std::min(naxis, kMaxDims))};
}

std::string naxes_text(const std::vector<long>& naxes) {
  std::string s;
  for (std::size_t i = 0; i < naxes.size(); ++i) s += (i ? " x " : "") + std::to_string(naxes[i]);
  return s.empty() ? "none" : s;
}

/// Refuses an image HDU whose header declares more data (|BITPIX| / 8 x NAXIS1 x NAXIS2 x ...
/// bytes) than the file holds after the header, before anything is allocated: a corrupt or
/// hostile NAXISn cannot ask for terabytes (found by tests/fuzz, issue 11).
void check_data_in_file(fitsfile* f, const std::string& path, const ImageParams& ip) {
  LONGLONG head = 0, data = 0, end = 0;
  int status = 0;
  fits_get_hduaddrll(f, &head, &data, &end, &status);
  check(status, path, "cannot locate the data unit");
  std::uint64_t bytes = static_cast<std::uint64_t>(std::abs(ip.bitpix) / 8);
  const bool empty = std::any_of(ip.naxes.begin(), ip.naxes.end(), [](long n) { return n <= 0; });
  for (long n : ip.naxes) {
    if (empty) bytes = 0;
    else bytes = bytes > UINT64_MAX / static_cast<std::uint64_t>(n) ? UINT64_MAX : bytes * static_cast<std::uint64_t>(n);
  }
  std::error_code ec;
  const std::uintmax_t size = std::filesystem::file_size(path, ec);
  const std::uintmax_t left = !ec && static_cast<std::uintmax_t>(data) < size ? size - static_cast<std::uintmax_t>(data) : 0;
  if (!ec && bytes > left)
    throw IoError(expected_got(path, "an image whose data fits in the file",
                               naxes_text(ip.naxes) + " pixels of BITPIX " + std::to_string(ip.bitpix) + " = " +
                                   std::to_string(bytes) + " bytes, " + std::to_string(left) + " in the file",
                               "the file is truncated or corrupt: its header declares more data than it holds"));
}

void read_pixels(fitsfile* f, const std::string& path, LONGLONG first, LONGLONG n, double* out) {
  int status = 0, anynul = 0;
  double nulval = 0;
  fits_read_img(f, TDOUBLE, first, n, &nulval, out, &anynul, &status);
  check(status, path, "cannot read the pixels, the file is truncated or corrupt");
}

/// A NaN or an Inf is bad input: IoError naming the file, the HDU and the first bad pixel as
/// numpy indexes it ([frame, ]row, column: astropy's data[k, iy, ix]). first: 1-based FITS
/// element number of out[0]; cols, rows: NAXIS1, NAXIS2.
void check_finite_pixels(const std::string& path, const std::string& hdu, const double* out, LONGLONG n,
                         LONGLONG first, long cols, long rows, bool cube) {
  for (LONGLONG k = 0; k < n; ++k) {
    if (std::isfinite(out[k])) continue;
    const LONGLONG e = first - 1 + k, plane = static_cast<LONGLONG>(cols) * rows;
    const LONGLONG frame = plane > 0 ? e / plane : 0, in_plane = plane > 0 ? e % plane : e;
    const std::string index = (cube ? std::to_string(frame) + ", " : "") + std::to_string(in_plane / std::max(cols, 1L)) +
                              ", " + std::to_string(in_plane % std::max(cols, 1L));
    throw IoError(expected_got(path + " (" + hdu + ")", "finite pixels",
                               std::string(std::isnan(out[k]) ? "NaN" : "Inf") + " at [" + index + "]",
                               "every image srtc reads must be finite (mask unwanted pixels with 0 in a pupil instead)"));
  }
}

/// Creates the temporary file of an atomic write (removing a stale one of a crashed run).
FitsHandle create_file(const AtomicFile& atomic) {
  FitsHandle h;
  int status = 0;
  if (inject_fault("open")) {
    throw IoError(atomic.failure("cannot create the temporary FITS file " + atomic.temp_path(), ENOSPC));
  }
  fits_create_diskfile(&h.f, atomic.temp_path().c_str(), &status);
  if (status) {
    h.f = nullptr;
    throw IoError(atomic.failure("cannot create the temporary FITS file " + atomic.temp_path() +
                                     " (the folder must exist and be writable)",
                                 fits_error_text(status)));
  }
  return h;
}

/// Flushes and closes (both checked: cfitsio writes its buffers there, where a full disk shows),
/// then commits the atomic file.
void finish(FitsHandle& h, AtomicFile& atomic) {
  int status = 0;
  fits_flush_file(h.f, &status);
  check_write(status, atomic, "fits_flush_file", "flush");
  fitsfile* f = h.f;
  h.f = nullptr;
  fits_close_file(f, &status);  // frees f even when it fails
  check_write(status, atomic, "fits_close_file", "close");
  atomic.commit();
}

/// Appends one 2-D image HDU (the primary when the file is empty) with its keywords and pixels.
template <class Scalar>
void append_image(fitsfile* f, const AtomicFile& atomic,
                  const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>& data, const FitsHeader& header,
                  const std::string& what) {
  constexpr bool kSingle = std::is_same_v<Scalar, float>;
  int status = 0;
  long naxes[2] = {static_cast<long>(data.cols()), static_cast<long>(data.rows())};  // NAXIS1 = columns
  fits_create_img(f, kSingle ? FLOAT_IMG : DOUBLE_IMG, 2, naxes, &status);
  check_write(status, atomic, "cannot create the " + what);
  write_header(f, header, atomic);
  // Row-major = FITS order (NAXIS1 fastest).
  const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm = data;
  if (rm.size() > 0) {
    fits_write_img(f, kSingle ? TFLOAT : TDOUBLE, 1, rm.size(), const_cast<Scalar*>(rm.data()), &status);
    check_write(status, atomic, "pixels of the " + what);
  }
  write_checksum(f, atomic, what);
}

template <class Scalar>
void write_image(const std::string& path, const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>& data,
                 const FitsHeader& header, const std::vector<FitsImageExtension>& extensions = {}) {
  for (std::size_t i = 0; i < extensions.size(); ++i) {
    if (extensions[i].extname.empty())
      throw InvalidArgument(expected_got("FITS " + path + ": image extension " + std::to_string(i + 1) + " EXTNAME",
                                         "a non-empty name", "''"));
    for (std::size_t j = 0; j < i; ++j)
      if (upper(extensions[j].extname) == upper(extensions[i].extname))
        throw InvalidArgument(expected_got("FITS " + path + ": EXTNAME", "unique names",
                                           "'" + extensions[i].extname + "' twice"));
  }
  AtomicFile atomic(path);
  FitsHandle h = create_file(atomic);
  append_image(h.f, atomic, data, header, "image");
  for (const FitsImageExtension& e : extensions) {
    FitsHeader eh = e.header;
    eh.set("EXTNAME", e.extname, "name of this extension");
    const std::string what = "extension " + e.extname;
    if (e.pixel == FitsPixel::kFloat32)
      append_image(h.f, atomic, Eigen::MatrixXf(e.data.cast<float>()), eh, what);
    else
      append_image(h.f, atomic, e.data, eh, what);
  }
  finish(h, atomic);
}

}  // namespace

// ------------------------------------------------------------------------------------------------
// Header

FitsHeader& FitsHeader::set(const std::string& key, const std::string& value, const std::string& comment) {
  for (auto& kw : keywords)
    if (upper(kw.key) == upper(key) && upper(key) != "COMMENT" && upper(key) != "HISTORY") {
      kw.value = value;
      kw.comment = comment;
      return *this;
    }
  keywords.push_back({key, value, comment});
  return *this;
}
FitsHeader& FitsHeader::set(const std::string& key, double value, const std::string& comment) {
  for (auto& kw : keywords)
    if (upper(kw.key) == upper(key)) return kw.value = value, kw.comment = comment, *this;
  keywords.push_back({key, value, comment});
  return *this;
}
FitsHeader& FitsHeader::set(const std::string& key, std::int64_t value, const std::string& comment) {
  for (auto& kw : keywords)
    if (upper(kw.key) == upper(key)) return kw.value = value, kw.comment = comment, *this;
  keywords.push_back({key, value, comment});
  return *this;
}
FitsHeader& FitsHeader::set(const std::string& key, bool value, const std::string& comment) {
  for (auto& kw : keywords)
    if (upper(kw.key) == upper(key)) return kw.value = value, kw.comment = comment, *this;
  keywords.push_back({key, value, comment});
  return *this;
}

const FitsKeyword* FitsHeader::find(const std::string& key) const {
  const std::string k = upper(key);
  for (const auto& kw : keywords)
    if (upper(kw.key) == k) return &kw;
  return nullptr;
}

std::string FitsHeader::get_string(const std::string& key) const {
  const auto* kw = find(key);
  if (!kw) throw IoError("FITS keyword " + key + " not found");
  if (const auto* s = std::get_if<std::string>(&kw->value)) return *s;
  throw IoError(expected_got("FITS keyword " + key, "a string", "a number or logical"));
}

double FitsHeader::get_double(const std::string& key) const {
  const auto d = find_double(key);
  if (!d) {
    if (!find(key)) throw IoError("FITS keyword " + key + " not found");
    throw IoError(expected_got("FITS keyword " + key, "a number", "a string or logical"));
  }
  return *d;
}

std::int64_t FitsHeader::get_int(const std::string& key) const {
  const auto* kw = find(key);
  if (!kw) throw IoError("FITS keyword " + key + " not found");
  if (const auto* i = std::get_if<std::int64_t>(&kw->value)) return *i;
  throw IoError(expected_got("FITS keyword " + key, "an integer", "another type"));
}

bool FitsHeader::get_bool(const std::string& key) const {
  const auto* kw = find(key);
  if (!kw) throw IoError("FITS keyword " + key + " not found");
  if (const auto* b = std::get_if<bool>(&kw->value)) return *b;
  throw IoError(expected_got("FITS keyword " + key, "a logical (T/F)", "another type"));
}

std::optional<double> FitsHeader::find_double(const std::string& key) const {
  const auto* kw = find(key);
  if (!kw) return std::nullopt;
  if (const auto* d = std::get_if<double>(&kw->value)) return *d;
  if (const auto* i = std::get_if<std::int64_t>(&kw->value)) return static_cast<double>(*i);
  return std::nullopt;
}

std::optional<std::string> FitsHeader::find_string(const std::string& key) const {
  const auto* kw = find(key);
  if (!kw) return std::nullopt;
  if (const auto* s = std::get_if<std::string>(&kw->value)) return *s;
  return std::nullopt;
}

namespace {
constexpr const char* kOptionKeyPrefix = "SRTC OPT ";  // written as HIERARCH SRTC OPT <key>
}

FitsHeader provenance_header(const Provenance& p) {
  FitsHeader h;
  h.set("SRTCVERS", p.srtc_version, "srtc version");
  h.set("GITREV", p.git_revision, "srtc git revision");
  h.set("DATE", p.created_utc, "file creation time (UTC)");
  h.set("CFGHASH", p.config_hash, "hash of the normalised srtc configuration");
  for (const auto& [k, v] : p.options) h.set(kOptionKeyPrefix + k, v);
  return h;
}

Provenance provenance_from_header(const FitsHeader& h) {
  Provenance p;
  p.srtc_version = h.find_string("SRTCVERS").value_or("");
  p.git_revision = h.find_string("GITREV").value_or("");
  p.created_utc = h.find_string("DATE").value_or("");
  p.config_hash = h.find_string("CFGHASH").value_or("");
  const std::string prefix = upper(kOptionKeyPrefix);
  for (const auto& kw : h.keywords) {
    if (upper(kw.key).rfind(prefix, 0) != 0) continue;
    std::string value;
    if (const auto* s = std::get_if<std::string>(&kw.value)) value = *s;
    // FITS keywords are upper case; srtc option keys are snake_case, so lower case restores them.
    std::string key = kw.key.substr(prefix.size());
    for (auto& c : key) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    p.options[key] = value;
  }
  return p;
}

// ------------------------------------------------------------------------------------------------
// Images and cubes

bool is_fits_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char card[9] = {};
  if (!in.read(card, 9)) return false;
  return std::string(card, 9) == "SIMPLE  =";
}

void write_fits_image(const std::string& path, const Eigen::MatrixXd& data, const FitsHeader& header) {
  write_image(path, data, header);
}
void write_fits_image(const std::string& path, const Eigen::MatrixXf& data, const FitsHeader& header) {
  write_image(path, data, header);
}

namespace {
/// The 2-D image of the current HDU (ip: its parameters, already checked to be 2-D).
FitsImage read_current_image(fitsfile* f, const std::string& path, const ImageParams& ip) {
  verify_checksum(f, path);
  FitsImage img;
  img.bitpix = ip.bitpix;
  img.header = read_header(f, path);
  const long cols = ip.naxes[0], rows = ip.naxes[1];
  check_data_in_file(f, path, ip);
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm(rows, cols);
  if (rm.size() > 0) read_pixels(f, path, 1, rm.size(), rm.data());
  check_finite_pixels(path, img.header.find_string("EXTNAME").value_or("primary HDU"), rm.data(), rm.size(), 1, cols,
                      rows, false);
  img.data = rm;
  return img;
}
}  // namespace

FitsImage read_fits_image(const std::string& path) {
  FitsHandle h = open_for_reading(path);
  move_to_image(h.f, path);
  const ImageParams ip = image_params(h.f, path);
  if (ip.naxes.size() != 2)
    throw IoError(expected_got(path, "a 2-D image", "NAXIS = " + std::to_string(ip.naxes.size()) + " (" +
                                                        naxes_text(ip.naxes) + ")",
                               ip.naxes.size() == 3 ? "read it as a cube" : ""));
  return read_current_image(h.f, path, ip);
}

FitsImage read_fits_matrix(const std::string& path) {
  FitsImage img = read_fits_image(path);
  if (img.bitpix != FLOAT_IMG && img.bitpix != DOUBLE_IMG)
    throw IoError(expected_got(path + ": BITPIX of a matrix", "-32 (float32) or -64 (float64)",
                               std::to_string(img.bitpix), "integer pixels are not a srtc matrix; rewrite it as float"));
  return img;
}

void write_fits_image(const std::string& path, const Eigen::MatrixXf& data, const FitsHeader& header,
                      const std::vector<FitsImageExtension>& extensions) {
  write_image(path, data, header, extensions);
}

FitsImage read_fits_extension(const std::string& path, const std::string& extname) {
  FitsHandle h = open_for_reading(path);
  int status = 0;
  fits_movnam_hdu(h.f, IMAGE_HDU, const_cast<char*>(extname.c_str()), 0, &status);
  if (status) {
    fits_clear_errmsg();
    throw IoError(expected_got(path, "an image extension EXTNAME = '" + extname + "'", "none",
                               "write the file with a srtc that stores it, or use `srtc inspect` to list the HDUs"));
  }
  const ImageParams ip = image_params(h.f, path);
  if (ip.naxes.size() != 2)
    throw IoError(expected_got(path + " extension " + extname, "a 2-D image",
                               "NAXIS = " + std::to_string(ip.naxes.size()) + " (" + naxes_text(ip.naxes) + ")"));
  return read_current_image(h.f, path, ip);
}

void write_fits_table(const std::string& path, const std::string& extname, const std::vector<FitsColumn>& columns,
                      const FitsHeader& header) {
  if (extname.empty())
    throw InvalidArgument(expected_got("FITS table " + path + ": EXTNAME", "a non-empty name", "''"));
  if (columns.empty()) throw InvalidArgument(expected_got("FITS table " + path + ": columns", ">= 1", "0"));
  const Eigen::Index n_rows = columns.front().values.size();
  for (const FitsColumn& c : columns) {
    if (c.name.empty())
      throw InvalidArgument(expected_got("FITS table " + path + ": TTYPE of a column", "a non-empty name", "''"));
    if (c.values.size() != n_rows)
      throw DimensionMismatch(expected_got("FITS table " + path + ": column " + c.name, std::to_string(n_rows) + " rows",
                                           std::to_string(c.values.size()) + " rows",
                                           "every column of a table has one value per row"));
  }
  AtomicFile atomic(path);
  FitsHandle h = create_file(atomic);
  int status = 0;
  fits_create_img(h.f, BYTE_IMG, 0, nullptr, &status);  // empty primary HDU: the provenance
  check_write(status, atomic, "cannot create the primary HDU");
  write_header(h.f, header, atomic);
  write_checksum(h.f, atomic, "primary HDU");
  std::vector<std::string> names, forms, units;
  for (const FitsColumn& c : columns) {
    names.push_back(c.name);
    forms.push_back("1D");  // one float64 per row
    units.push_back(c.unit);
  }
  std::vector<char*> tt, tf, tu;
  for (std::size_t i = 0; i < columns.size(); ++i) {
    tt.push_back(names[i].data());
    tf.push_back(forms[i].data());
    tu.push_back(units[i].data());
  }
  fits_create_tbl(h.f, BINARY_TBL, static_cast<LONGLONG>(n_rows), static_cast<int>(columns.size()), tt.data(),
                  tf.data(), tu.data(), extname.c_str(), &status);
  check_write(status, atomic, "cannot create the binary table " + extname);
  write_header(h.f, header, atomic);
  for (std::size_t i = 0; i < columns.size(); ++i) {
    if (n_rows == 0) break;
    Eigen::VectorXd v = columns[i].values;
    fits_write_col(h.f, TDOUBLE, static_cast<int>(i + 1), 1, 1, static_cast<LONGLONG>(n_rows), v.data(), &status);
    check_write(status, atomic, "column " + columns[i].name + " of table " + extname);
  }
  write_checksum(h.f, atomic, "table " + extname);
  finish(h, atomic);
}

void write_fits_cube(const std::string& path, const std::vector<Eigen::ArrayXXd>& frames, const FitsHeader& header,
                     FitsPixel pixel) {
  const Eigen::Index rows = frames.empty() ? 0 : frames.front().rows();
  const Eigen::Index cols = frames.empty() ? 0 : frames.front().cols();
  for (std::size_t k = 0; k < frames.size(); ++k)
    check_shape("write_fits_cube " + path + ": frame " + std::to_string(k), frames[k].rows(), frames[k].cols(), rows, cols, "",
                "every frame of a cube has the same size");
  AtomicFile atomic(path);
  FitsHandle h = create_file(atomic);
  int status = 0;
  long naxes[3] = {static_cast<long>(cols), static_cast<long>(rows), static_cast<long>(frames.size())};
  fits_create_img(h.f, pixel == FitsPixel::kFloat32 ? FLOAT_IMG : DOUBLE_IMG, 3, naxes, &status);
  check_write(status, atomic, "cannot create the cube");
  write_header(h.f, header, atomic);
  Eigen::Array<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm;
  const LONGLONG frame_size = static_cast<LONGLONG>(rows) * cols;
  for (std::size_t k = 0; k < frames.size() && frame_size > 0; ++k) {
    rm = frames[k];
    fits_write_img(h.f, TDOUBLE, 1 + static_cast<LONGLONG>(k) * frame_size, frame_size, rm.data(), &status);
    check_write(status, atomic, "frame " + std::to_string(k));
  }
  write_checksum(h.f, atomic, "cube");
  finish(h, atomic);
}

FitsCube read_fits_cube(const std::string& path) {
  FitsHandle h = open_for_reading(path);
  move_to_image(h.f, path);
  const ImageParams ip = image_params(h.f, path);
  if (ip.naxes.size() != 3)
    throw IoError(expected_got(path, "a 3-D cube (NAXIS = 3)",
                               "NAXIS = " + std::to_string(ip.naxes.size()) + " (" + naxes_text(ip.naxes) + ")"));
  verify_checksum(h.f, path);
  FitsCube cube;
  cube.bitpix = ip.bitpix;
  cube.header = read_header(h.f, path);
  const long cols = ip.naxes[0], rows = ip.naxes[1], n = ip.naxes[2];
  const LONGLONG frame_size = static_cast<LONGLONG>(rows) * cols;
  check_data_in_file(h.f, path, ip);
  if (frame_size == 0 && n > 0)  // no data to bound NAXIS3, which would drive the loop below
    throw IoError(expected_got(path, "frames of at least one pixel", naxes_text(ip.naxes)));
  Eigen::Array<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm(rows, cols);
  cube.frames.reserve(static_cast<std::size_t>(n));
  for (long k = 0; k < n; ++k) {
    if (frame_size > 0) {
      read_pixels(h.f, path, 1 + k * frame_size, frame_size, rm.data());
      check_finite_pixels(path, "cube", rm.data(), frame_size, 1 + k * frame_size, cols, rows, true);
    }
    cube.frames.emplace_back(rm);
  }
  return cube;
}

struct FitsCubeReader::Impl {
  FitsHandle h;
  std::string path;
  long cols = 0, rows = 0, n = 0;
  Eigen::Array<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm;
};

FitsCubeReader::FitsCubeReader(const std::string& path) : impl_(std::make_unique<Impl>()) {
  FitsHandle opened = open_for_reading(path);
  impl_->h.f = opened.f;  // the reader owns the file from here
  opened.f = nullptr;
  impl_->path = path;
  move_to_image(impl_->h.f, path);
  const ImageParams ip = image_params(impl_->h.f, path);
  if (ip.naxes.size() != 3)
    throw IoError(expected_got(path, "a 3-D cube (NAXIS = 3)",
                               "NAXIS = " + std::to_string(ip.naxes.size()) + " (" + naxes_text(ip.naxes) + ")"));
  impl_->cols = ip.naxes[0], impl_->rows = ip.naxes[1], impl_->n = ip.naxes[2];
  impl_->rm.resize(impl_->rows, impl_->cols);
}
FitsCubeReader::~FitsCubeReader() = default;
FitsCubeReader::FitsCubeReader(FitsCubeReader&&) noexcept = default;
FitsCubeReader& FitsCubeReader::operator=(FitsCubeReader&&) noexcept = default;
long FitsCubeReader::n_frames() const { return impl_->n; }
long FitsCubeReader::rows() const { return impl_->rows; }
long FitsCubeReader::cols() const { return impl_->cols; }

void FitsCubeReader::read(long k, Eigen::ArrayXXd& frame) {
  auto& m = *impl_;
  if (k < 0 || k >= m.n)
    throw InvalidArgument(expected_got(m.path + " frame index", "0 .. " + std::to_string(m.n - 1), std::to_string(k)));
  const LONGLONG frame_size = static_cast<LONGLONG>(m.rows) * m.cols;
  if (frame_size > 0) {
    read_pixels(m.h.f, m.path, 1 + k * frame_size, frame_size, m.rm.data());
    check_finite_pixels(m.path, "cube", m.rm.data(), frame_size, 1 + k * frame_size, m.cols, m.rows, true);
  }
  frame = m.rm;
}

std::vector<FitsHduInfo> list_fits_hdus(const std::string& path) {
  FitsHandle h = open_for_reading(path);
  int status = 0, n = 0;
  fits_get_num_hdus(h.f, &n, &status);
  check(status, path, "cannot count the HDUs");
  std::vector<FitsHduInfo> out;
  for (int i = 1; i <= n; ++i) {
    int hdutype = 0;
    fits_movabs_hdu(h.f, i, &hdutype, &status);
    check(status, path, "cannot move to HDU " + std::to_string(i - 1));
    FitsHduInfo info;
    info.index = i - 1;
    info.type = hdutype == IMAGE_HDU ? "image" : hdutype == ASCII_TBL ? "ascii_table" : "binary_table";
    verify_checksum(h.f, path);
    info.header = read_header(h.f, path);
    info.extname = info.header.find_string("EXTNAME").value_or("");
    if (hdutype == IMAGE_HDU) {
      const ImageParams ip = image_params(h.f, path);
      info.bitpix = ip.bitpix;
      info.naxes.assign(ip.naxes.begin(), ip.naxes.end());
    } else {
      long rows = 0;
      int cols = 0;
      fits_get_num_rows(h.f, &rows, &status);
      fits_get_num_cols(h.f, &cols, &status);
      check(status, path, "cannot read the table size");
      info.naxes = {cols, rows};
    }
    out.push_back(std::move(info));
  }
  return out;
}

}  // namespace srtc::io
