#include "common/features/image_ops.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace mavloc {
namespace {

inline uint8_t Saturate8(float v) { return static_cast<uint8_t>(std::clamp(std::lround(v), 0L, 255L)); }

template <typename T>
void LoadPaddedRow(const T* row, int width, int radius, Border border, float* padded) {
  for (int i = -radius; i < 0; ++i) padded[i + radius] = static_cast<float>(row[BorderIndex(i, width, border)]);
  for (int i = 0; i < width; ++i) padded[i + radius] = static_cast<float>(row[i]);
  for (int i = width; i < width + radius; ++i) padded[i + radius] = static_cast<float>(row[BorderIndex(i, width, border)]);
}

}  // namespace

namespace {
void Grow(BilinearTaps* t, int n) {
  if (t->i0.size() < static_cast<size_t>(n)) {
    t->i0.resize(static_cast<size_t>(n));
    t->i1.resize(static_cast<size_t>(n));
    t->w1.resize(static_cast<size_t>(n));
  }
}
void Fill(BilinearTaps* t, int n, float scale, int count) {
  Grow(t, n);
  for (int i = 0; i < n; ++i) {
    const float f = std::clamp((static_cast<float>(i) + 0.5f) * scale - 0.5f, 0.0f, static_cast<float>(count - 1));
    const int i0 = std::min(static_cast<int>(f), count - 1);
    t->i0[static_cast<size_t>(i)] = i0;
    t->i1[static_cast<size_t>(i)] = std::min(i0 + 1, count - 1);
    t->w1[static_cast<size_t>(i)] = f - static_cast<float>(i0);
  }
}
}  // namespace

void BilinearTaps::Make(int dst, int src) { Fill(this, dst, static_cast<float>(src) / static_cast<float>(dst), src); }

void BilinearTaps::MakeTiles(int dst, int tile, int cells) { Fill(this, dst, 1.0f / static_cast<float>(tile), cells); }

int BorderIndex(int i, int n, Border border) {
  if (n == 1) return 0;
  switch (border) {
    case Border::kReplicate:
      return std::clamp(i, 0, n - 1);
    case Border::kReflect:
      while (i < 0 || i >= n) i = i < 0 ? -i - 1 : 2 * n - i - 1;
      return i;
    case Border::kReflect101:
      while (i < 0 || i >= n) i = i < 0 ? -i : 2 * n - i - 2;
      return i;
  }
  return std::clamp(i, 0, n - 1);
}

int GaussianRadius(double sigma) { return std::max(1, static_cast<int>(std::ceil(3.0 * sigma))); }

void GaussianKernel(double sigma, int radius, float* weights) {
  double sum = 0;
  for (int i = -radius; i <= radius; ++i) sum += std::exp(-0.5 * i * i / (sigma * sigma));
  for (int i = -radius; i <= radius; ++i)
    weights[i + radius] = static_cast<float>(std::exp(-0.5 * i * i / (sigma * sigma)) / sum);
}

// ---- Gaussian blur --------------------------------------------------------------

GaussianBlur::GaussianBlur(double sigma, int radius, Border border)
    : radius_(radius > 0 ? radius : GaussianRadius(sigma)), border_(border) {
  if (!(sigma > 0)) throw std::invalid_argument("GaussianBlur: sigma must be > 0");
  kernel_.resize(static_cast<size_t>(2 * radius_ + 1));
  GaussianKernel(sigma, radius_, kernel_.data());
}

void GaussianBlur::Apply(const cv::Mat& src, cv::Mat* dst) {
  const int w = src.cols, h = src.rows, r = radius_;
  const bool is_float = src.type() == CV_32FC1;
  if (!is_float && src.type() != CV_8UC1) throw std::invalid_argument("GaussianBlur: CV_8UC1 or CV_32FC1 only");
  dst->create(h, w, src.type());
  if (rows_.size() < static_cast<size_t>(w) * h) rows_.resize(static_cast<size_t>(w) * h);
  if (padded_.size() < static_cast<size_t>(w + 2 * r)) padded_.resize(static_cast<size_t>(w + 2 * r));
  const float* k = kernel_.data();
  const int taps = 2 * r + 1;
  for (int y = 0; y < h; ++y) {
    if (is_float)
      LoadPaddedRow(src.ptr<float>(y), w, r, border_, padded_.data());
    else
      LoadPaddedRow(src.ptr<uint8_t>(y), w, r, border_, padded_.data());
    // Tap by tap over the whole row: the inner loop runs along x (vectorised).
    float* out = rows_.data() + static_cast<size_t>(y) * w;
    const float* p = padded_.data();
    for (int x = 0; x < w; ++x) out[x] = k[0] * p[x];
    for (int j = 1; j < taps; ++j) {
      const float kj = k[j];
      const float* pj = p + j;
      for (int x = 0; x < w; ++x) out[x] += kj * pj[x];
    }
  }
  // Vertical pass: whole rows at a time (the inner loop runs along x).
  float* acc = padded_.data();  // reused as the accumulator row (w <= its size)
  for (int y = 0; y < h; ++y) {
    std::fill(acc, acc + w, 0.0f);
    for (int j = 0; j < taps; ++j) {
      const float* row = rows_.data() + static_cast<size_t>(BorderIndex(y + j - r, h, border_)) * w;
      const float kj = k[j];
      for (int x = 0; x < w; ++x) acc[x] += kj * row[x];
    }
    if (is_float) {
      std::copy(acc, acc + w, dst->ptr<float>(y));
    } else {
      uint8_t* out = dst->ptr<uint8_t>(y);
      for (int x = 0; x < w; ++x) out[x] = static_cast<uint8_t>(std::min(acc[x] + 0.5f, 255.0f));
    }
  }
}

// ---- CLAHE ----------------------------------------------------------------------

Clahe::Clahe(float clip_limit, int tile_px) : clip_limit_(clip_limit), tile_px_(tile_px), histogram_(256) {
  if (!(clip_limit > 0) || tile_px < 2) throw std::invalid_argument("Clahe: clip_limit > 0 and tile_px >= 2");
}

void Clahe::Apply(const cv::Mat& src, cv::Mat* dst) {
  if (src.type() != CV_8UC1) throw std::invalid_argument("Clahe: CV_8UC1 only");
  const int w = src.cols, h = src.rows;
  dst->create(h, w, CV_8UC1);
  const int tiles_x = std::max(1, (w + tile_px_ / 2) / tile_px_);
  const int tiles_y = std::max(1, (h + tile_px_ / 2) / tile_px_);
  const int tile_w = (w + tiles_x - 1) / tiles_x, tile_h = (h + tiles_y - 1) / tiles_y;
  if (luts_.size() < static_cast<size_t>(tiles_x * tiles_y * 256)) luts_.resize(static_cast<size_t>(tiles_x * tiles_y * 256));
  for (int ty = 0; ty < tiles_y; ++ty)
    for (int tx = 0; tx < tiles_x; ++tx) {
      const int x0 = tx * tile_w, x1 = std::min(w, x0 + tile_w), y0 = ty * tile_h, y1 = std::min(h, y0 + tile_h);
      std::fill(histogram_.begin(), histogram_.end(), 0);
      for (int y = y0; y < y1; ++y) {
        const uint8_t* row = src.ptr<uint8_t>(y);
        for (int x = x0; x < x1; ++x) ++histogram_[row[x]];
      }
      const int area = std::max(1, (x1 - x0) * (y1 - y0));
      const int limit = std::max(1, static_cast<int>(clip_limit_ * area / 256.0f));
      int excess = 0;
      for (int& c : histogram_)
        if (c > limit) {
          excess += c - limit;
          c = limit;
        }
      const int each = excess / 256, rest = excess % 256;
      for (int& c : histogram_) c += each;
      if (rest > 0) {
        const int step = std::max(256 / rest, 1);
        for (int i = 0, given = 0; i < 256 && given < rest; i += step, ++given) ++histogram_[static_cast<size_t>(i)];
      }
      uint8_t* lut = &luts_[static_cast<size_t>((ty * tiles_x + tx) * 256)];
      const float scale = 255.0f / static_cast<float>(area);
      int sum = 0;
      for (int i = 0; i < 256; ++i) {
        sum += histogram_[static_cast<size_t>(i)];
        lut[i] = Saturate8(static_cast<float>(sum) * scale);
      }
    }
  // Blend the four nearest tile mappings by the pixel's position between
  // the tile centres (clamped at the outer half tiles).
  columns_.MakeTiles(w, tile_w, tiles_x);
  rows_.MakeTiles(h, tile_h, tiles_y);
  for (int y = 0; y < h; ++y) {
    const size_t ty0 = static_cast<size_t>(rows_.i0[static_cast<size_t>(y)]), ty1 = static_cast<size_t>(rows_.i1[static_cast<size_t>(y)]);
    const float wy = rows_.w1[static_cast<size_t>(y)];
    const uint8_t* top = &luts_[ty0 * tiles_x * 256];
    const uint8_t* bottom = &luts_[ty1 * tiles_x * 256];
    const uint8_t* in = src.ptr<uint8_t>(y);
    uint8_t* out = dst->ptr<uint8_t>(y);
    for (int x = 0; x < w; ++x) {
      const size_t a0 = static_cast<size_t>(columns_.i0[static_cast<size_t>(x)]) * 256 + in[x];
      const size_t a1 = static_cast<size_t>(columns_.i1[static_cast<size_t>(x)]) * 256 + in[x];
      const float wx = columns_.w1[static_cast<size_t>(x)];
      const float upper = top[a0] + wx * (static_cast<float>(top[a1]) - top[a0]);
      const float lower = bottom[a0] + wx * (static_cast<float>(bottom[a1]) - bottom[a0]);
      out[x] = static_cast<uint8_t>(upper + wy * (lower - upper) + 0.5f);
    }
  }
}

// ---- local contrast normalisation -----------------------------------------------

namespace {
int Reduction(float sigma) { return std::max(1, static_cast<int>(sigma / 2.5f)); }
double RemainingSigma(float sigma, int d) {
  // A box of width d has variance d^2 / 12; the rest of sigma at the reduced scale.
  return std::sqrt(std::max(static_cast<double>(sigma) * sigma - d * d / 12.0, 0.25)) / d;
}
}  // namespace

LocalContrastNormalizer::LocalContrastNormalizer(float sigma_px, float floor_gray)
    : floor_gray_(floor_gray), reduction_(Reduction(sigma_px)),
      blur_(RemainingSigma(sigma_px, Reduction(sigma_px)), 0, Border::kReflect) {
  if (!(sigma_px > 0) || !(floor_gray > 0)) throw std::invalid_argument("LocalContrastNormalizer: sigma and floor > 0");
}

void LocalContrastNormalizer::Apply(const cv::Mat& src, cv::Mat* dst) {
  if (src.type() != CV_8UC1) throw std::invalid_argument("LocalContrastNormalizer: CV_8UC1 only");
  const int w = src.cols, h = src.rows, d = reduction_;
  const int sw = (w + d - 1) / d, sh = (h + d - 1) / d;
  dst->create(h, w, CV_8UC1);
  small_mean_.create(sh, sw, CV_32FC1);
  small_square_.create(sh, sw, CV_32FC1);
  // Box averages of I and I^2 over d x d blocks (the last ones partial).
  for (int by = 0; by < sh; ++by) {
    float* m = small_mean_.ptr<float>(by);
    float* q = small_square_.ptr<float>(by);
    std::fill(m, m + sw, 0.0f);
    std::fill(q, q + sw, 0.0f);
    const int y0 = by * d, y1 = std::min(h, y0 + d);
    for (int y = y0; y < y1; ++y) {
      const uint8_t* row = src.ptr<uint8_t>(y);
      for (int bx = 0, x = 0; bx < sw; ++bx) {
        float sum = 0, sum_sq = 0;
        for (const int x1 = std::min(w, x + d); x < x1; ++x) {
          const float v = row[x];
          sum += v;
          sum_sq += v * v;
        }
        m[bx] += sum;
        q[bx] += sum_sq;
      }
    }
    for (int bx = 0; bx < sw; ++bx) {
      const float n = static_cast<float>((std::min(w, (bx + 1) * d) - bx * d) * (y1 - y0));
      m[bx] /= n;
      q[bx] /= n;
    }
  }
  blur_.Apply(small_mean_, &blurred_mean_);
  blur_.Apply(small_square_, &blurred_square_);
  // Bilinear back to full size, then the normalisation, one pass.
  columns_.Make(w, sw);
  rows_.Make(h, sh);
  for (int y = 0; y < h; ++y) {
    const int y0 = rows_.i0[static_cast<size_t>(y)], y1 = rows_.i1[static_cast<size_t>(y)];
    const float wy = rows_.w1[static_cast<size_t>(y)];
    const float* m0 = blurred_mean_.ptr<float>(y0);
    const float* m1 = blurred_mean_.ptr<float>(y1);
    const float* q0 = blurred_square_.ptr<float>(y0);
    const float* q1 = blurred_square_.ptr<float>(y1);
    const uint8_t* in = src.ptr<uint8_t>(y);
    uint8_t* out = dst->ptr<uint8_t>(y);
    for (int x = 0; x < w; ++x) {
      const int x0 = columns_.i0[static_cast<size_t>(x)], x1 = columns_.i1[static_cast<size_t>(x)];
      const float wx = columns_.w1[static_cast<size_t>(x)];
      const float mt = m0[x0] + wx * (m0[x1] - m0[x0]), mb = m1[x0] + wx * (m1[x1] - m1[x0]);
      const float qt = q0[x0] + wx * (q0[x1] - q0[x0]), qb = q1[x0] + wx * (q1[x1] - q1[x0]);
      const float mean = mt + wy * (mb - mt), square = qt + wy * (qb - qt);
      const float sd = std::sqrt(std::max(square - mean * mean, 0.0f)) + floor_gray_;
      const float v = 128.0f + 32.0f * (static_cast<float>(in[x]) - mean) / sd;
      out[x] = static_cast<uint8_t>(std::clamp(v, 0.0f, 255.0f) + 0.5f);
    }
  }
}

// ---- gradients ------------------------------------------------------------------

void ScharrGradients(const cv::Mat& src, cv::Mat* gx, cv::Mat* gy) {
  if (src.type() != CV_8UC1) throw std::invalid_argument("ScharrGradients: CV_8UC1 only");
  const int w = src.cols, h = src.rows;
  gx->create(h, w, CV_16SC1);
  gy->create(h, w, CV_16SC1);
  for (int y = 0; y < h; ++y) {
    const uint8_t* up = src.ptr<uint8_t>(BorderIndex(y - 1, h, Border::kReflect101));
    const uint8_t* mid = src.ptr<uint8_t>(y);
    const uint8_t* down = src.ptr<uint8_t>(BorderIndex(y + 1, h, Border::kReflect101));
    int16_t* ox = gx->ptr<int16_t>(y);
    int16_t* oy = gy->ptr<int16_t>(y);
    auto at = [&](int x, auto f) {
      const int l = BorderIndex(x - 1, w, Border::kReflect101), r = BorderIndex(x + 1, w, Border::kReflect101);
      f(l, x, r);
    };
    auto gradient = [&](int l, int c, int r) {
      ox[c] = static_cast<int16_t>(3 * (up[r] - up[l]) + 10 * (mid[r] - mid[l]) + 3 * (down[r] - down[l]));
      oy[c] = static_cast<int16_t>(3 * (down[l] - up[l]) + 10 * (down[c] - up[c]) + 3 * (down[r] - up[r]));
    };
    at(0, gradient);
    for (int x = 1; x < w - 1; ++x) gradient(x - 1, x, x + 1);
    if (w > 1) at(w - 1, gradient);
  }
}

// ---- resize and remap -------------------------------------------------------------

void ResizeBilinear(const cv::Mat& src, cv::Mat* dst, BilinearTaps* columns, BilinearTaps* rows) {
  const int dw = dst->cols, dh = dst->rows;
  columns->Make(dw, src.cols);
  rows->Make(dh, src.rows);
  for (int y = 0; y < dh; ++y) {
    const uint8_t* r0 = src.ptr<uint8_t>(rows->i0[static_cast<size_t>(y)]);
    const uint8_t* r1 = src.ptr<uint8_t>(rows->i1[static_cast<size_t>(y)]);
    const float wy = rows->w1[static_cast<size_t>(y)];
    uint8_t* out = dst->ptr<uint8_t>(y);
    for (int x = 0; x < dw; ++x) {
      const int x0 = columns->i0[static_cast<size_t>(x)], x1 = columns->i1[static_cast<size_t>(x)];
      const float wx = columns->w1[static_cast<size_t>(x)];
      const float top = r0[x0] + wx * static_cast<float>(r0[x1] - r0[x0]);
      const float bottom = r1[x0] + wx * static_cast<float>(r1[x1] - r1[x0]);
      out[x] = static_cast<uint8_t>(top + wy * (bottom - top) + 0.5f);
    }
  }
}

RemapTable::RemapTable(const cv::Mat& map_x, const cv::Mat& map_y, int src_width, int src_height)
    : width_(map_x.cols), height_(map_x.rows), src_width_(src_width), src_height_(src_height) {
  if (map_x.type() != CV_32FC1 || map_y.type() != CV_32FC1 || map_x.size() != map_y.size() || src_width < 2 ||
      src_height < 2)
    throw std::invalid_argument("RemapTable: two CV_32FC1 maps of one size and a source of at least 2 x 2");
  offset_.resize(static_cast<size_t>(width_) * height_);
  weights_.resize(offset_.size() * 4);
  for (int y = 0; y < height_; ++y)
    for (int x = 0; x < width_; ++x) {
      const size_t i = static_cast<size_t>(y) * width_ + x;
      const float fx = map_x.at<float>(y, x), fy = map_y.at<float>(y, x);
      if (!(fx >= 0 && fy >= 0 && fx <= src_width - 1 && fy <= src_height - 1)) {
        offset_[i] = -1;
        continue;
      }
      // The last row/column samples from the pair before it with weight 1.
      const int x0 = std::min(static_cast<int>(fx), src_width - 2), y0 = std::min(static_cast<int>(fy), src_height - 2);
      const float ax = fx - static_cast<float>(x0), ay = fy - static_cast<float>(y0);
      offset_[i] = y0 * src_width + x0;
      int w[4] = {static_cast<int>(std::lround((1 - ax) * (1 - ay) * 1024)),
                  static_cast<int>(std::lround(ax * (1 - ay) * 1024)),
                  static_cast<int>(std::lround((1 - ax) * ay * 1024)), static_cast<int>(std::lround(ax * ay * 1024))};
      // The rounded weights sum to 1024 exactly: the largest takes the difference.
      *std::max_element(w, w + 4) += 1024 - (w[0] + w[1] + w[2] + w[3]);
      for (int k = 0; k < 4; ++k) weights_[4 * i + static_cast<size_t>(k)] = static_cast<uint16_t>(w[k]);
    }
}

void RemapTable::Apply(const cv::Mat& src, cv::Mat* dst, uint8_t outside) const {
  if (src.type() != CV_8UC1 || src.cols != src_width_ || src.rows != src_height_ || !src.isContinuous())
    throw std::invalid_argument("RemapTable::Apply: a continuous CV_8UC1 source of the table's size");
  dst->create(height_, width_, CV_8UC1);
  const uint8_t* s = src.ptr<uint8_t>(0);
  for (int y = 0; y < height_; ++y) {
    uint8_t* out = dst->ptr<uint8_t>(y);
    const size_t row = static_cast<size_t>(y) * width_;
    for (int x = 0; x < width_; ++x) {
      const int32_t o = offset_[row + x];
      if (o < 0) {
        out[x] = outside;
        continue;
      }
      const uint16_t* w = &weights_[4 * (row + x)];
      const uint8_t* p = s + o;
      out[x] = static_cast<uint8_t>((w[0] * p[0] + w[1] * p[1] + w[2] * p[src_width_] + w[3] * p[src_width_ + 1] + 512) >> 10);
    }
  }
}

}  // namespace mavloc
