#include "rewam/core/plan_render.h"

#include <gtest/gtest.h>

#include "rewam/core/error.h"
#include "test_scenes.h"

namespace rewam {
namespace {

TEST(PlanRender, ProfileOfConstantAcceleration) {
  std::vector<TrajectoryPoint> pts;
  for (int k = 0; k <= 40; ++k) {
    const double t = 0.1 * k;
    pts.push_back({t, Pose2(10.0 * t + 0.5 * t * t, 0, 0)});  // v = 10 + t, a = 1
  }
  const Profile p = LongitudinalProfile(Trajectory(pts));
  ASSERT_EQ(p.speed.size(), 40u);
  ASSERT_EQ(p.accel.size(), 39u);
  ASSERT_EQ(p.jerk.size(), 38u);
  EXPECT_NEAR(p.speed[0].first, 0.05, 1e-12);
  EXPECT_NEAR(p.speed[0].second, 10.05, 1e-9);  // mean speed over [0, 0.1]
  for (const auto& [t, a] : p.accel) EXPECT_NEAR(a, 1.0, 1e-6) << t;
  for (const auto& [t, j] : p.jerk) EXPECT_NEAR(j, 0.0, 1e-4) << t;
}

TEST(PlanRender, ReversingGivesNegativeSpeed) {
  const auto back = Trajectory::FromPoses({{0, 0, 0}, {-0.5, 0, 0}, {-1.0, 0, 0}}, 0.1);
  const Profile p = LongitudinalProfile(back);
  EXPECT_NEAR(p.speed[0].second, -5.0, 1e-12);
}

TEST(PlanRender, PictureHasEveryLayer) {
  const Scene s = testing::MakeStraightRoadScene();
  PlanPicture pic;
  pic.scene = &s;
  const Trajectory human = s.ego.FutureTrajectory();
  for (int m = 0; m < 3; ++m) pic.ego_modes.push_back(human.ToGlobal(Pose2(0, 0.5 * m, 0)));
  pic.raw_plan = pic.ego_modes[1];
  pic.refined_plan = human;
  pic.agent_predictions = {{human.ToGlobal(Pose2(30, 0, 0))}};
  pic.limits = ProfileLimits{-4.05, 2.40, 4.13};
  const std::string svg = RenderPlanSvg(pic);
  EXPECT_EQ(svg.rfind("<svg", 0), 0u);
  EXPECT_NE(svg.find("longitudinal jerk"), std::string::npos);
  EXPECT_NE(svg.find("comfort limit"), std::string::npos);
  EXPECT_NE(svg.find("stroke-width=\"3.50\""), std::string::npos);  // the bold refined plan
  EXPECT_NE(svg.find("test/straight"), std::string::npos);
  size_t svgs = 0;
  for (size_t at = svg.find("<svg"); at != std::string::npos; at = svg.find("<svg", at + 1)) ++svgs;
  EXPECT_EQ(svgs, 2u);  // the page and the nested bird's-eye view
  EXPECT_THROW((void)RenderPlanSvg(PlanPicture{}), Error);
}

TEST(PlanRender, IndexEscapesText) {
  const std::string html = HtmlIndex("a <b>", {{"s&1", "x.svg", {{"PDMS", "<90>"}}}});
  EXPECT_NE(html.find("a &lt;b&gt;"), std::string::npos);
  EXPECT_NE(html.find("s&amp;1"), std::string::npos);
  EXPECT_NE(html.find("&lt;90&gt;"), std::string::npos);
  EXPECT_EQ(html.find("<90>"), std::string::npos);
}

}  // namespace
}  // namespace rewam
