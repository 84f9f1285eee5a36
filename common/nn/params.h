// Parameters of a model as ONE flat buffer with a stable layout: a ParamLayout lists named
// tensors in registration order (fixed offsets), and hashes model type + names + shapes into an
// architecture hash; Params<T> is the flat buffer (values, or gradients of the same layout).
// Export to and import from WeightSnapshotData (common/core/weights.h) and the weight file, which
// refuse weights of another architecture with Status::Mismatch.
// Thread-safety: ParamLayout is immutable once the model is built and may then be shared by any
// number of threads; Params<T> is a plain value (concurrent reads are fine, writes need external
// synchronisation). Free functions are re-entrant.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "common/core/status.h"
#include "common/core/weights.h"
#include "common/nn/tensor.h"

namespace rdar::nn {

// Index of a tensor within its ParamLayout.
struct ParamId {
  int index = -1;
  bool valid() const { return index >= 0; }
};

// How a tensor is initialised by Params<T>::InitFromSeed.
enum class Init {
  kZeros,
  kOnes,
  kUniformFanIn,  // U(-s/sqrt(rows), s/sqrt(rows)) with s = scale (rows = fan-in of an x·W weight)
  kXavier,        // U(-a, a), a = scale * sqrt(6 / (rows + cols))
  kNormal,        // N(0, scale²)
};

struct TensorInfo {
  std::string name;   // unique, dotted: "encoder.block0.attn.q.w"
  int rows = 0;
  int cols = 0;
  size_t offset = 0;  // into the flat buffer, in scalars
  Init init = Init::kZeros;
  float scale = 1.f;
  bool decay = true;  // subject to (decoupled) weight decay; false for biases and norm gains
  size_t size() const { return static_cast<size_t>(rows) * cols; }
};

// The list of a model's tensors. Layers register theirs in their constructors, so the layout is
// the construction order: build a model the same way and it has the same layout and hash.
class ParamLayout {
 public:
  // `model_type` names the architecture family ("rdar_scorer_c", "driving_policy") and enters the
  // hash, so two models with equal shapes but different meaning never load each other's weights.
  explicit ParamLayout(std::string model_type = "");

  // Registers a rows × cols tensor; throws std::invalid_argument on a duplicate or empty name or
  // a non-positive shape (a programming error found at start-up).
  ParamId Add(const std::string& name, int rows, int cols, Init init, float scale = 1.f, bool decay = true);

  const std::string& model_type() const { return model_type_; }
  size_t size() const { return size_; }  // total scalars
  int num_tensors() const { return static_cast<int>(tensors_.size()); }
  const TensorInfo& info(ParamId id) const { return tensors_[static_cast<size_t>(id.index)]; }
  const std::vector<TensorInfo>& tensors() const { return tensors_; }
  std::optional<ParamId> Find(const std::string& name) const;
  // Stable 64-bit hash (FNV-1a) of model_type and every tensor's name, rows and cols in order.
  uint64_t ArchHash() const;
  // "<model_type>: <n> tensors, <m> parameters, arch 0x<hash>".
  std::string Summary() const;

 private:
  std::string model_type_;
  std::vector<TensorInfo> tensors_;
  size_t size_ = 0;
};

// A flat buffer over a layout: parameter values, or gradients (same layout, same offsets). The
// buffer is allocated at Eigen's maximum alignment, so that every tensor view has the same
// alignment in every run and process: Eigen's vectorised kernels then add in the same order and
// training is bit-reproducible whatever else the heap holds (with std::vector's 16-byte alignment
// the same updates could differ in the last bits, which Adam amplifies).
template <typename T>
class Params {
 public:
  using Buffer = std::vector<T, Eigen::aligned_allocator<T>>;
  Params() = default;
  // Zero-filled buffer of layout->size() scalars.
  explicit Params(std::shared_ptr<const ParamLayout> layout);

  const ParamLayout& layout() const { return *layout_; }
  const std::shared_ptr<const ParamLayout>& layout_ptr() const { return layout_; }
  size_t size() const { return data_.size(); }
  T* data() { return data_.data(); }
  const T* data() const { return data_.data(); }
  Buffer& values() { return data_; }
  const Buffer& values() const { return data_; }

  // rows × cols row-major view of one tensor.
  Eigen::Map<Mat<T>> operator[](ParamId id) {
    const TensorInfo& t = layout_->info(id);
    return Eigen::Map<Mat<T>>(data_.data() + t.offset, t.rows, t.cols);
  }
  Eigen::Map<const Mat<T>> operator[](ParamId id) const {
    const TensorInfo& t = layout_->info(id);
    return Eigen::Map<const Mat<T>>(data_.data() + t.offset, t.rows, t.cols);
  }

  void SetZero();
  // Deterministic initialisation: tensor i is drawn from a counter-based generator keyed by
  // (seed, its name), so values do not depend on the platform's <random> nor on other tensors.
  void InitFromSeed(uint64_t seed);
  // this += other (e.g. summing per-thread gradient buffers). Layouts must be the same object or
  // have the same hash.
  void AddFrom(const Params<T>& other);
  void Scale(T factor);
  T SquaredNorm() const;
  bool AllFinite() const;
  // Same layout, values converted (float ↔ double for gradient checks).
  template <typename U>
  Params<U> Cast() const {
    Params<U> out(layout_);
    for (size_t i = 0; i < data_.size(); ++i) out.values()[i] = static_cast<U>(data_[i]);
    return out;
  }

 private:
  std::shared_ptr<const ParamLayout> layout_;
  Buffer data_;
};

// Scales `grads` so that its global L2 norm is at most max_norm (no-op when max_norm <= 0 or the
// norm is already below). Returns the norm before clipping.
template <typename T>
T ClipGradNorm(Params<T>* grads, T max_norm);

// XXH3-64 of the parameters' bytes (the WeightSnapshot checksum).
uint64_t ParamsChecksum(const float* data, size_t n);

// The weights of `params` as a sealed snapshot of `version` (model name = the layout's model type).
WeightSnapshotData ExportSnapshot(const Params<float>& params, uint64_t version = 0);
// The accept path of weights into a model: CheckSnapshot (common/core/weights.h) against the
// layout's model type, architecture hash and size, the checksum and, when given, the version
// rule "not older than `at_least`"; then the copy. *params is unchanged on refusal.
Status ImportSnapshot(const WeightSnapshotData& snapshot, Params<float>* params, std::optional<uint64_t> at_least = std::nullopt);

// The weight file (RDARWTS1, WriteSnapshotFile) of `params` as version 0; LoadParams reads it (or
// an older RDARPRM1 parameter file) through ImportSnapshot. NotFound / IoError / Corruption /
// Mismatch name the file.
Status SaveParams(const Params<float>& params, const std::string& path, Durability durability = Durability::kFsync);
Status LoadParams(const std::string& path, Params<float>* params);

}  // namespace rdar::nn
