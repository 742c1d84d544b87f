#include "bodymodel/version.hpp"
namespace bodymodel {
const char* version() { return "0.1.0"; }
}
