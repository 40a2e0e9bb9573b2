#include "infer.hpp"

#include <algorithm>
#include <cstddef>
#include <filesystem>
#include <iostream>
#include <sedloss/error.hpp>
#include <vector>

#include "checkpoint.hpp"
#include "inference.hpp"
#include "visualize.hpp"

namespace sednet {

namespace fs = std::filesystem;

int run_infer(const infer_options& o) {
  configure_threads(o.threads);
  GwcNet model = make_model(o.net);
  if (!o.loadckpt.empty()) load_model_weights(*model, o.loadckpt);
  model->eval();
  LafNet laf = o.laf_ckpt.empty() ? LafNet(nullptr) : load_lafnet(o.laf_ckpt);
  const float_image left = read_rgb(o.left);
  const float_image right = read_rgb(o.right);
  SEDLOSS_CHECK(left.width == right.width && left.height == right.height,
                "infer: '" << o.left << "' is " << left.width << "x" << left.height << " but '"
                           << o.right << "' is " << right.width << "x" << right.height);
  // The test-time protocol of the reference (KITTI): zeros above and to the right.
  stereo_batch b;
  b.batch = 1;
  stereo_sample s;
  s.top_pad = (16 - left.height % 16) % 16;
  s.right_pad = (16 - left.width % 16) % 16;
  b.height = left.height + s.top_pad;
  b.width = left.width + s.right_pad;
  auto pad = [&](const float_image& img) {
    const std::vector<float> chw = normalise_imagenet(img);
    std::vector<float> out(static_cast<std::size_t>(3) * b.height * b.width, 0.0f);
    for (int c = 0; c < 3; ++c)
      for (int y = 0; y < img.height; ++y)
        std::copy_n(&chw[(static_cast<std::size_t>(c) * img.height + y) * img.width], img.width,
                    &out[(static_cast<std::size_t>(c) * b.height + y + s.top_pad) * b.width]);
    return out;
  };
  b.left = pad(left);
  b.right = pad(right);
  b.samples.push_back(s);
  const prediction p = predict(model, b, o.max_memory_gb, laf.is_empty() ? nullptr : &laf).front();
  fs::create_directories(o.out);
  write_npy_image(o.out + "/disp.npy", p.disparity, p.width, p.height);
  write_disparity_png(o.out + "/disp.png", p.disparity, p.width, p.height, o.net.maxdisp);
  if (!p.log_sigma.empty()) {
    write_npy_image(o.out + "/log_sigma.npy", p.log_sigma, p.width, p.height);
    write_uncertainty_png(o.out + "/uncertainty.png", p.log_sigma, p.width, p.height);
  }
  if (!p.confidence.empty()) {
    write_npy_image(o.out + "/confidence.npy", p.confidence, p.width, p.height);
    write_confidence_png(o.out + "/confidence.png", p.confidence, p.width, p.height);
  }
  std::cout << "wrote " << o.out << "/disp.npy" << (p.log_sigma.empty() ? "" : ", log_sigma.npy")
            << (p.confidence.empty() ? "" : ", confidence.npy") << " (" << p.height << "x"
            << p.width << ")" << std::endl;
  return 0;
}

}  // namespace sednet
