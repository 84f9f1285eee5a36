#include <gtest/gtest.h>

#include "common/nn/nn.h"

namespace rdar::nn {
namespace {

TEST(ParamLayout, HashIsStable) {
  ParamLayout a("m"), b("m");
  Linear la(&a, "l", 3, 4), lb(&b, "l", 3, 4);
  EXPECT_EQ(a.ArchHash(), b.ArchHash());
}

}  // namespace
}  // namespace rdar::nn
