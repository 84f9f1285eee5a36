// Umbrella header of the neural-network core (rdar::nn): tensors, parameters, layers, attention,
// Adam and threading. See layers.h for the forward/backward scheme, tensor.h for conventions.
#pragma once

#include "common/nn/adam.h"
#include "common/nn/attention.h"
#include "common/nn/layers.h"
#include "common/nn/params.h"
#include "common/nn/tensor.h"
#include "common/nn/threading.h"
