#pragma once
namespace bodymodel {
// Bumped when the native API or the model file format changes.
const char* version();
}
